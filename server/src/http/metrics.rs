//! `GET /metrics`: the loop's measurements in the OpenMetrics text format (which Prometheus
//! scrapes), read from the latest snapshot on each scrape by a prometheus-client collector.

use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::{Registry, Unit};

use std::sync::Arc;

use super::App;
use crate::mavlink::LinkStats;
use crate::realtime::Handle;

/// The registry with the loop's collector.
pub struct Metrics {
    registry: Registry,
}

impl Metrics {
    /// A registry reading `handle`'s snapshots.
    pub fn new(handle: Handle, mavlink: Option<Arc<LinkStats>>) -> Self {
        let mut registry = Registry::with_prefix("mluas");
        registry.register_collector(Box::new(LoopCollector(handle, mavlink)));
        Self { registry }
    }

    /// The exposition text.
    pub fn encode(&self) -> String {
        let mut text = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut text, &self.registry);
        text
    }
}

struct LoopCollector(Handle, Option<Arc<LinkStats>>);

impl std::fmt::Debug for LoopCollector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LoopCollector")
    }
}

fn gauge(e: &mut DescriptorEncoder, name: &str, help: &str, unit: Option<&Unit>, v: f64) -> std::fmt::Result {
    let g = ConstGauge::new(v);
    g.encode(e.encode_descriptor(name, help, unit, g.metric_type())?)
}

fn counter(e: &mut DescriptorEncoder, name: &str, help: &str, v: u64) -> std::fmt::Result {
    let c = ConstCounter::new(v);
    c.encode(e.encode_descriptor(name, help, None, c.metric_type())?)
}

impl Collector for LoopCollector {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        let snap = self.0.snapshot();
        let s = &snap.stats;
        let sec = Some(&Unit::Seconds);
        gauge(&mut e, "sim_time", "Sim time of the current run", sec, snap.sim_time())?;
        gauge(&mut e, "run", "Run number", None, snap.run as f64)?;
        gauge(&mut e, "wall_time", "Wall time spent running", sec, s.wall_time)?;
        gauge(&mut e, "real_time_factor", "Sim s per wall s over the last second", None, s.real_time_factor)?;
        gauge(
            &mut e,
            "real_time_factor_total",
            "Sim s per wall s over all running",
            None,
            s.real_time_factor_total,
        )?;
        gauge(&mut e, "tick_lateness_p50", "Median tick lateness", sec, s.lateness.p50_us * 1e-6)?;
        gauge(&mut e, "tick_lateness_p99", "99th percentile tick lateness", sec, s.lateness.p99_us * 1e-6)?;
        gauge(&mut e, "tick_lateness_max", "Largest tick lateness", sec, s.lateness.max_us * 1e-6)?;
        counter(&mut e, "steps", "Physics steps taken", s.steps)?;
        counter(&mut e, "overruns", "Ticks started more than one period late", s.overruns)?;
        counter(&mut e, "resyncs", "Clock re-anchors after falling far behind", s.resyncs)?;
        counter(&mut e, "commands", "Commands applied", s.commands)?;
        counter(&mut e, "commands_dropped", "Commands refused: queue full", s.commands_dropped)?;
        if let Some(m) = &self.1 {
            let get = |c: &std::sync::atomic::AtomicU64| c.load(std::sync::atomic::Ordering::Relaxed);
            counter(&mut e, "mavlink_frames_sent", "MAVLink frames sent", get(&m.sent))?;
            counter(&mut e, "mavlink_frames_received", "Valid MAVLink frames received", get(&m.received))?;
            counter(
                &mut e,
                "mavlink_malformed",
                "Datagrams dropped: no valid MAVLink frame",
                get(&m.malformed),
            )?;
            counter(
                &mut e,
                "mavlink_tcp_discarded_bytes",
                "TCP stream bytes in no valid MAVLink frame",
                get(&m.tcp_discarded_bytes),
            )?;
            counter(
                &mut e,
                "mavlink_tcp_dropped",
                "Frames dropped for a slow TCP client",
                get(&m.tcp_dropped),
            )?;
            counter(
                &mut e,
                "mavlink_unsigned_rejected",
                "Frames dropped with signing on: unsigned or MAVLink 1",
                get(&m.unsigned_rejected),
            )?;
            counter(
                &mut e,
                "mavlink_bad_signature",
                "Frames dropped with signing on: wrong signature or replayed timestamp",
                get(&m.bad_signature),
            )?;
        }
        Ok(())
    }
}

/// Prometheus/OpenMetrics exposition of the loop's statistics.
#[utoipa::path(get, path = "/metrics", tag = "server",
    responses((status = 200, description = "OpenMetrics text", content_type = "application/openmetrics-text", body = String)))]
pub async fn metrics(State(app): State<App>) -> Response {
    let ctype = "application/openmetrics-text; version=1.0.0; charset=utf-8";
    ([(header::CONTENT_TYPE, ctype)], app.metrics.encode()).into_response()
}

//! The server's metrics, in the OpenMetrics text format that Prometheus scrapes (`GET /metrics`):
//! one prometheus-client registry to which the loop and each service add a collector of their own
//! (a list of metric sources, read on each scrape). The HTTP service only encodes it.

use prometheus_client::collector::Collector;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::counter::{ConstCounter, Counter};
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::{Registry, Unit};

use crate::realtime::Handle;

/// The registry: the loop's collector, and one per service.
pub struct Metrics {
    registry: Registry,
}

impl Metrics {
    /// A registry with the loop's collector, reading `handle`'s snapshots.
    pub fn new(handle: Handle) -> Self {
        let mut registry = Registry::with_prefix("mluas");
        registry.register_collector(Box::new(LoopCollector(handle)));
        Self { registry }
    }

    /// Adds a service's metric source.
    pub fn register(&mut self, source: Box<dyn Collector>) {
        self.registry.register_collector(source);
    }

    /// The exposition text.
    pub fn encode(&self) -> String {
        let mut text = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut text, &self.registry);
        text
    }
}

struct LoopCollector(Handle);

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct ListenerLabel {
    listener: &'static str,
}

impl std::fmt::Debug for LoopCollector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LoopCollector")
    }
}

/// Encodes gauge `name` with value `v`.
pub fn gauge(
    e: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    unit: Option<&Unit>,
    v: f64,
) -> std::fmt::Result {
    let g = ConstGauge::new(v);
    g.encode(e.encode_descriptor(name, help, unit, g.metric_type())?)
}

/// Encodes counter `name` with value `v`.
pub fn counter(e: &mut DescriptorEncoder, name: &str, help: &str, v: u64) -> std::fmt::Result {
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
        counter(
            &mut e,
            "lockstep_foreign_controls",
            "Lockstep commands refused: from a controller other than the run's",
            s.foreign_controls,
        )?;
        let missed = Family::<ListenerLabel, Counter>::default();
        for (listener, n) in self.0.notices_missed() {
            missed.get_or_create(&ListenerLabel { listener: listener.name() }).inc_by(n);
        }
        missed.encode(e.encode_descriptor(
            "notices_missed",
            "Notices (events, missions, failsafes) a listener missed by falling 1024 behind",
            None,
            missed.metric_type(),
        )?)?;
        Ok(())
    }
}

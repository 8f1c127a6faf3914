//! The telemetry streams: each MAV, the chain, each payload and the clock, at `zenoh.telemetry_rate`
//! from the loop's snapshots, only when the simulation has stepped (sim time increases along every
//! stream). The task paces itself by the loop's [`Ticker`](crate::realtime::Ticker), so a sample
//! leaves as its step ends, not up to a tick later. Publishers drop on congestion and keep their
//! latest sample for late joiners (zenoh-ext advanced publishers with a one-sample cache).

use std::time::Duration;

use mluas_protocol::disturbance::FaultPhase;
use mluas_protocol::state::State;
use mluas_protocol::streams::{ChainTelemetry, MavTelemetry, PayloadTelemetry, SimClock};
use zenoh::Session;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig};

use super::{Ctx, json};

async fn telemetry_publisher(session: &Session, key: String) -> zenoh::Result<AdvancedPublisher<'_>> {
    session
        .declare_publisher(key)
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Drop)
        .cache(CacheConfig::default().max_samples(1))
        .publisher_detection()
        .await
}

/// Per-stream publication counters.
#[derive(Default)]
struct Seqs {
    mav: [u64; 4],
    chain: u64,
    payload: [u64; 3],
    clock: u64,
}

/// The telemetry streams at `period`, from the snapshots, only when the simulation has stepped. A
/// put that fails is counted and the stream goes on; failing to declare the publishers ends the
/// task (its supervisor restarts it).
pub(super) async fn run(c: Ctx, period: Duration) {
    let declared: zenoh::Result<_> = async {
        let mut mavs = Vec::new();
        for i in 1..=4 {
            mavs.push(telemetry_publisher(&c.session, c.keys.mav_telemetry(i)).await?);
        }
        let chain = telemetry_publisher(&c.session, c.keys.chain_state()).await?;
        let mut payloads = Vec::new();
        for j in 1..=3 {
            payloads.push(telemetry_publisher(&c.session, c.keys.payload_state(j)).await?);
        }
        let clock = telemetry_publisher(&c.session, c.keys.clock()).await?;
        Ok((mavs, chain, payloads, clock))
    }
    .await;
    let (mavs, chain, payloads, clock) = match declared {
        Ok(p) => p,
        Err(e) => return tracing::error!(error = %e, "zenoh telemetry publishers"),
    };
    let put = |r: zenoh::Result<()>| {
        if let Err(e) = r {
            c.stats.put_failed("telemetry", &e);
        }
    };
    let mut seq = Seqs::default();
    let mut last = (0, u64::MAX);
    let mut ticker = c.handle.ticker(period);
    loop {
        tokio::select! {
            () = ticker.tick() => {}
            () = c.shutdown.cancelled() => return,
        }
        let snap = c.handle.snapshot();
        if (snap.run, snap.steps) == last {
            continue; // not stepped since: nothing new
        }
        last = (snap.run, snap.steps);
        let s = snap.to_state();
        for (i, p) in mavs.iter().enumerate() {
            seq.mav[i] += 1;
            put(p.put(json(&mav_telemetry(&s, i, seq.mav[i]))).await);
        }
        seq.chain += 1;
        put(chain.put(json(&chain_telemetry(&s, seq.chain))).await);
        for (j, p) in payloads.iter().enumerate() {
            seq.payload[j] += 1;
            put(p.put(json(&payload_telemetry(&s, j, seq.payload[j]))).await);
        }
        seq.clock += 1;
        put(clock.put(json(&sim_clock(&s, seq.clock))).await);
    }
}

/// MAV `i` (0-based) of state `s`.
fn mav_telemetry(s: &State, i: usize, seq: u64) -> MavTelemetry {
    MavTelemetry { sim_time: s.sim_time, wall_clock: s.wall_clock, seq, run: s.run, mav: s.mavs[i] }
}

fn chain_telemetry(s: &State, seq: u64) -> ChainTelemetry {
    ChainTelemetry {
        sim_time: s.sim_time,
        seq,
        run: s.run,
        phase: s.phase,
        chain: s.chain,
        reference: s.reference,
        tracking_error: s.tracking_error,
        control: s.control,
        wind: s.wind.velocity,
        active_faults: s.faults.iter().filter(|f| f.phase == FaultPhase::Active).count(),
    }
}

fn payload_telemetry(s: &State, j: usize, seq: u64) -> PayloadTelemetry {
    PayloadTelemetry { sim_time: s.sim_time, seq, run: s.run, payload: s.payloads[j] }
}

fn sim_clock(s: &State, seq: u64) -> SimClock {
    SimClock {
        sim_time: s.sim_time,
        seq,
        run: s.run,
        steps: s.steps,
        mode: s.mode,
        real_time_factor: s.real_time_factor,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mluas_protocol::disturbance::{Fault, FaultKind, FaultRecord};

    fn state() -> State {
        let (ctx, _thread) = tokio::runtime::Runtime::new().unwrap().block_on(super::super::tests::rig(None));
        ctx.handle.snapshot().to_state()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_stream_ticks_as_a_step_is_published_and_at_its_period_while_paused() {
        let (ctx, _thread) = super::super::tests::rig(None).await;
        tokio::time::sleep(Duration::from_millis(100)).await; // the loop has begun
        let period = Duration::from_millis(300);
        let mut ticker = ctx.handle.ticker(period);
        let t0 = std::time::Instant::now();
        ticker.tick().await;
        assert!(
            t0.elapsed() >= period - Duration::from_millis(10),
            "paused: nothing published, a period waited"
        );
        // A fresh ticker: its first tick is at once, then it waits for the next snapshot.
        let slow = Duration::from_secs(5);
        let mut ticker = ctx.handle.ticker(slow);
        let waiting = tokio::spawn(async move {
            ticker.tick().await;
            std::time::Instant::now()
        });
        tokio::time::sleep(Duration::from_millis(200)).await; // it is waiting
        let before = ctx.handle.snapshot().steps;
        let t0 = std::time::Instant::now();
        ctx.handle.request(|r| crate::realtime::Command::Step(1, r)).await.unwrap();
        let told = waiting.await.unwrap();
        assert!(told >= t0, "not before the step");
        assert!(told - t0 < slow / 2, "told as the step's snapshot is out, not at the period");
        assert_eq!(ctx.handle.snapshot().steps, before + 1);
    }

    #[test]
    fn each_stream_carries_its_own_part_of_the_state_and_its_sequence_number() {
        let mut s = state();
        s.faults = vec![
            FaultRecord {
                id: 1,
                fault: Fault { at: None, until: None, kind: FaultKind::MotorStuck { mav: 1 } },
                phase: FaultPhase::Active,
            },
            FaultRecord {
                id: 2,
                fault: Fault { at: None, until: None, kind: FaultKind::MotorStuck { mav: 2 } },
                phase: FaultPhase::Pending,
            },
        ];
        let m = mav_telemetry(&s, 2, 7);
        assert_eq!((m.seq, m.run, m.mav), (7, s.run, s.mavs[2]));
        let c = chain_telemetry(&s, 3);
        assert_eq!((c.seq, c.active_faults, c.chain), (3, 1, s.chain), "only the active fault counts");
        let p = payload_telemetry(&s, 1, 9);
        assert_eq!((p.seq, p.payload), (9, s.payloads[1]));
        let k = sim_clock(&s, 4);
        assert_eq!((k.seq, k.steps, k.mode), (4, s.steps, s.mode));
    }
}

//! `mluas.Simulation`: the closed loop of `mluas-sim` stepped from Python exactly as `run` steps
//! it, with its events and its summary.

use std::collections::VecDeque;
use std::sync::{Mutex, MutexGuard};

use mluas_protocol::events::Event;
use mluas_sim::run::Recorder;
use mluas_sim::scenario::{RunLength, ScenarioConfig};
use mluas_sim::simulation::{Sample, Simulation as Core};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::json;
use crate::config::{refused, reseeded, scenario};

/// Events kept for [`Simulation::events`] at most: past that the oldest are dropped and counted
/// (`events_dropped`).
pub const MAX_EVENTS: usize = 4096;

/// A call of [`Simulation::step`] for this many steps or more releases the GIL while it steps.
const DETACH_FROM: u64 = 64;

/// A run of a scenario, stepped from Python.
///
/// `Simulation(config=None, *, duration=100.0, seed=None)`: `config` is a server's configuration
/// file as TOML text (its service tables, such as `[http]`, are left out; none: the paper's
/// scenario), validated as `serve` and `run` validate it (a refusal raises `ConfigError` naming
/// the field); the run completes `duration` s of sim time after the reference starts; `seed`
/// replaces the file's seeds of the noise, the wind and the tracker. The same config and seed give the same run,
/// bit for bit, as `mluas-server run` gives.
#[pyclass(module = "mluas", frozen)]
pub struct Simulation {
    inner: Mutex<Inner>,
}

struct Inner {
    cfg: ScenarioConfig,
    length: RunLength,
    sim: Core,
    recorder: Recorder,
    /// The events of the step being taken (reused: no allocation per step).
    step_events: Vec<Event>,
    /// The events not yet taken by `events()` (at most [`MAX_EVENTS`]).
    events: VecDeque<Event>,
    dropped: u64,
}

impl Inner {
    fn new(cfg: ScenarioConfig, length: RunLength) -> PyResult<Self> {
        let sim = Core::new(cfg.clone(), length).map_err(refused)?;
        Ok(Self {
            cfg,
            length,
            sim,
            recorder: Recorder::new(),
            step_events: Vec::new(),
            events: VecDeque::new(),
            dropped: 0,
        })
    }

    /// Up to `n` steps, as `mluas_sim::run` takes them; the steps taken (fewer once the run ends).
    fn step(&mut self, n: u64) -> u64 {
        let start = self.sim.plant().steps();
        for _ in 0..n {
            if self.sim.exit().is_some() {
                break;
            }
            let Self { sim, recorder, step_events, events, dropped, .. } = self;
            step_events.clear();
            sim.step(&mut |e| step_events.push(e));
            recorder.record(sim, step_events);
            for e in step_events.drain(..) {
                if events.len() == MAX_EVENTS {
                    events.pop_front();
                    *dropped += 1;
                }
                events.push_back(e);
            }
        }
        self.sim.plant().steps() - start
    }
}

impl Simulation {
    fn lock(&self) -> PyResult<MutexGuard<'_, Inner>> {
        self.inner
            .lock()
            .map_err(|_| PyRuntimeError::new_err("this simulation panicked in a step: make a new one"))
    }
}

#[pymethods]
impl Simulation {
    #[new]
    #[pyo3(signature = (config=None, *, duration=100.0, seed=None))]
    fn new(config: Option<&str>, duration: f64, seed: Option<u64>) -> PyResult<Self> {
        let cfg = scenario(config, seed)?;
        let length = RunLength::fixed(duration).map_err(refused)?;
        Ok(Self { inner: Mutex::new(Inner::new(cfg, length)?) })
    }

    /// Takes up to `n` physics steps of `dt` (releasing the GIL for 64 or more) and returns how
    /// many it took: fewer once the run has ended (`ended`), none after.
    #[pyo3(signature = (n=1))]
    fn step(&self, py: Python<'_>, n: u64) -> PyResult<u64> {
        if n < DETACH_FROM {
            return Ok(self.lock()?.step(n));
        }
        py.detach(|| self.lock().map(|mut inner| inner.step(n)))
    }

    /// Starts the run again from rest with the same scenario and length (and `seed`, if given,
    /// for its noise and wind); the events not taken are dropped.
    #[pyo3(signature = (*, seed=None))]
    fn reset(&self, seed: Option<u64>) -> PyResult<()> {
        let mut inner = self.lock()?;
        let cfg = reseeded(inner.cfg.clone(), seed)?;
        *inner = Inner::new(cfg, inner.length)?;
        Ok(())
    }

    /// Plant time, s.
    #[getter]
    fn t(&self) -> PyResult<f64> {
        Ok(self.lock()?.sim.plant().time())
    }

    /// Physics steps taken.
    #[getter]
    fn steps(&self) -> PyResult<u64> {
        Ok(self.lock()?.sim.plant().steps())
    }

    /// The physics step dt, s.
    #[getter]
    fn dt(&self) -> PyResult<f64> {
        Ok(self.lock()?.cfg.dt)
    }

    /// The sim time at which the run completes, s.
    #[getter]
    fn end_time(&self) -> PyResult<f64> {
        Ok(self.lock()?.sim.end_time())
    }

    /// The reference's phase: `reach`, `swoop`, `stabilise` (or a manoeuvre's).
    #[getter]
    fn phase(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.sim.phase().name())
    }

    /// Whether the run has ended (see `exit`).
    #[getter]
    fn ended(&self) -> PyResult<bool> {
        Ok(self.lock()?.sim.exit().is_some())
    }

    /// How the run ended, as in `summary.json` (`{"status": "completed", ...}`), or None.
    #[getter]
    fn exit<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.lock()?.sim.exit().map(|e| json(py, e)).transpose()
    }

    /// Events dropped because more than 4,096 waited for `events()`.
    #[getter]
    fn events_dropped(&self) -> PyResult<u64> {
        Ok(self.lock()?.dropped)
    }

    /// The scenario as TOML (with its seed): what `Simulation(config)` makes this run again.
    #[getter]
    fn config(&self) -> PyResult<String> {
        toml::to_string(&self.lock()?.cfg).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// The events since the last call, oldest first, as dicts (as on `/api/v1/events`).
    fn events<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let events: Vec<Event> = self.lock()?.events.drain(..).collect();
        json(py, &events)
    }

    /// The run's summary so far, as `summary.json` has it (without `wall_time_s`).
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let inner = self.lock()?;
        json(py, &inner.recorder.summary(&inner.sim))
    }

    /// The state now, as numpy arrays: q and q̇ (8: x, z, Θ1..3, β1..3; m, rad), the MAVs'
    /// attitudes, rates and thrusts (4), the reference q^d, q̇^d, q̈^d, e, u, ρ, η and σ (5: x, z,
    /// Θ1..3; η and σ None for a controller without them), the loads (3, kg), the objects (3 × 2,
    /// m) and which wait (3), the wind (2, m/s), the active faults and the phase.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.lock()?.sim.sample();
        state(py, &s)
    }
}

pub(crate) fn state<'py>(py: Python<'py>, s: &Sample) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let vector = |v: &[f64]| PyArray1::from_slice(py, v);
    d.set_item("t", s.t)?;
    d.set_item("phase", s.phase.name())?;
    d.set_item("q", vector(s.state.q.as_slice()))?;
    d.set_item("q_dot", vector(s.state.qd.as_slice()))?;
    d.set_item("attitude", vector(&s.state.attitude))?;
    d.set_item("attitude_rate", vector(&s.state.attitude_rate))?;
    d.set_item("thrust", vector(&s.thrust))?;
    d.set_item("reference", vector(s.reference.q.as_slice()))?;
    d.set_item("reference_rate", vector(s.reference.qd.as_slice()))?;
    d.set_item("reference_accel", vector(s.reference.qdd.as_slice()))?;
    d.set_item("error", vector(s.error.as_slice()))?;
    d.set_item("u", vector(s.u.as_slice()))?;
    d.set_item("rho", vector(s.rho.as_slice()))?;
    d.set_item("eta", s.gains.map(|g| vector(g.as_slice())))?;
    d.set_item("sigma", s.sigma.map(|g| vector(g.as_slice())))?;
    d.set_item("loads", vector(&s.loads))?;
    let objects: Vec<f64> = s.objects.iter().flat_map(|p| [p.x, p.y]).collect();
    d.set_item("objects", PyArray1::from_vec(py, objects).reshape([3, 2])?)?;
    d.set_item("waiting", PyArray1::from_slice(py, &s.waiting))?;
    d.set_item("wind", vector(&[s.air.x, s.air.y]))?;
    d.set_item("faults_active", s.faults_active)?;
    Ok(d)
}

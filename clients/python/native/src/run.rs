//! One call each: `mluas.run`, a headless run as `mluas-server run` makes it,
//! `mluas.inspect`, the model at one state as `mluas-server inspect` evaluates it, and
//! `mluas.allocate`, the thrust allocation of one u.

use std::collections::BTreeMap;

use mluas_protocol::inspect::InspectRequest;
use mluas_sim::rule::Range;
use mluas_sim::scenario::RunLength;
use mluas_sim::simulation::Sample;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{exactly, json, rows};
use crate::config::{invalid, refused, scenario};

/// `run(config=None, *, duration=100.0, log_period=0.01, seed=None)`: the scenario run headless
/// for `duration` s (the GIL released meanwhile), sampled every `log_period` s as
/// `mluas-server run` samples `timeseries.csv`. Returns a dict: `summary` (as `summary.json`,
/// without `wall_time_s`), `events` (every event, in order) and `samples`, a dict of numpy arrays
/// with one row a sample: `t`, `q` and `q_dot` (N × 8), `reference`, `reference_rate`, `error`,
/// `u` and `rho` (N × 5), `thrust` and `attitude` (N × 4), `loads` (N × 3), `wind` (N × 2), and
/// `phase` (a list of names).
#[pyfunction]
#[pyo3(signature = (config=None, *, duration=100.0, log_period=0.01, seed=None))]
pub(crate) fn run<'py>(
    py: Python<'py>,
    config: Option<&str>,
    duration: f64,
    log_period: f64,
    seed: Option<u64>,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = scenario(config, seed)?;
    RunLength::fixed(duration).map_err(refused)?;
    Range::closed(cfg.dt, duration.max(cfg.dt), "s")
        .check(log_period)
        .map_err(|r| invalid("log_period", r))?;
    let out = py.detach(move || mluas_sim::run::run(cfg, duration, log_period)).map_err(refused)?;
    let result = PyDict::new(py);
    result.set_item("summary", json(py, &out.summary)?)?;
    result.set_item("events", json(py, &out.events)?)?;
    result.set_item("samples", samples(py, &out.samples)?)?;
    Ok(result)
}

fn samples<'py>(py: Python<'py>, s: &[Sample]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t", s.iter().map(|s| s.t).collect::<Vec<_>>())?;
    d.set_item("phase", s.iter().map(|s| s.phase.name()).collect::<Vec<_>>())?;
    d.set_item("q", rows::<_, 8, _>(py, s, |s| s.state.q.into())?)?;
    d.set_item("q_dot", rows::<_, 8, _>(py, s, |s| s.state.qd.into())?)?;
    d.set_item("reference", rows::<_, 5, _>(py, s, |s| s.reference.q.into())?)?;
    d.set_item("reference_rate", rows::<_, 5, _>(py, s, |s| s.reference.qd.into())?)?;
    d.set_item("error", rows::<_, 5, _>(py, s, |s| s.error.into())?)?;
    d.set_item("u", rows::<_, 5, _>(py, s, |s| s.u.into())?)?;
    d.set_item("rho", rows::<_, 5, _>(py, s, |s| s.rho.into())?)?;
    d.set_item("thrust", rows(py, s, |s| s.thrust)?)?;
    d.set_item("attitude", rows(py, s, |s| s.state.attitude)?)?;
    d.set_item("loads", rows(py, s, |s| s.loads)?)?;
    d.set_item("wind", rows(py, s, |s| [s.air.x, s.air.y])?)?;
    Ok(d)
}

/// `inspect(q, qdot, thrust, rotor_attitude, params=None)`: the full and reduced models at one
/// state, as `mluas-server inspect` gives them (a dict: `mass_matrix`, `bias` = C q̇ + G,
/// `thrust_force`, `friction_force`, `accel`, `energy`, `positions`, `reduced`). `q` and `qdot`
/// have 8 values, `thrust` and `rotor_attitude` 4; `params` overrides Table I by name.
#[pyfunction]
#[pyo3(signature = (q, qdot, thrust, rotor_attitude, params=None))]
pub(crate) fn inspect(
    py: Python<'_>,
    q: Vec<f64>,
    qdot: Vec<f64>,
    thrust: Vec<f64>,
    rotor_attitude: Vec<f64>,
    params: Option<BTreeMap<String, f64>>,
) -> PyResult<Bound<'_, PyAny>> {
    let request = InspectRequest {
        q: exactly("q", q)?,
        qdot: exactly("qdot", qdot)?,
        thrust: exactly("thrust", thrust)?,
        rotor_attitude: exactly("rotor_attitude", rotor_attitude)?,
        params: params.unwrap_or_default(),
    };
    let report = mluas_sim::inspect::inspect(&request).map_err(|e| PyValueError::new_err(e.to_string()))?;
    json(py, &report)
}

/// `allocate(u, theta, config=None)`: the thrust allocation of the generalized control `u` (5: N,
/// N, N·m ×3) at link angles `theta` (3, rad), with the config's `[allocation]` and link length
/// (none: the paper's), as the simulation allocates each control tick. A dict: `thrust` and
/// `demand` (4, N: after and before the limits), `attitude` (θ^d, rad), `saturated` (4) and
/// `singular`.
#[pyfunction]
#[pyo3(signature = (u, theta, config=None))]
pub(crate) fn allocate<'py>(
    py: Python<'py>,
    u: Vec<f64>,
    theta: Vec<f64>,
    config: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = scenario(config, None)?;
    let u: [f64; 5] = exactly("u", u)?;
    let theta: [f64; 3] = exactly("theta", theta)?;
    for (field, values) in [("u", &u[..]), ("theta", &theta[..])] {
        if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
            return Err(invalid(field, format!("must be finite (got {bad})")));
        }
    }
    let a = mluas_sim::allocation::allocate(&cfg.allocation, &u.into(), theta, cfg.plant.l_l);
    let d = PyDict::new(py);
    d.set_item("thrust", a.thrust.to_vec())?;
    d.set_item("demand", a.demand.to_vec())?;
    d.set_item("attitude", a.attitude)?;
    d.set_item("saturated", a.saturated.to_vec())?;
    d.set_item("singular", a.singular)?;
    Ok(d)
}

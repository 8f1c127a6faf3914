//! `SwoopTask`: one chain flying the learning task ([`crate::task`]) from Python, what
//! `mluas.gym.SwoopEnv` steps; and what it shares with the vector one: the settings from Python,
//! an action checked on the way in, the reward's terms as a dict.

use std::collections::BTreeMap;
use std::sync::{Mutex, MutexGuard};

use mluas_sim::scenario::{RunLength, ScenarioConfig};
use numpy::{PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::arrays::json;
use crate::config::{episode, invalid, refused, reseeded, scenario};
use crate::task::{Mode, OBS, Outcome, Reward, Settings, Task, Weights};

/// The settings from Python: `mode`, `duration` (s), `scale` (one value per action component),
/// `weights` (a dict of `tracking`, `picks`, `effort`, `failure`).
pub(crate) fn settings(
    mode: &str,
    duration: f64,
    scale: Option<Vec<f64>>,
    weights: Option<BTreeMap<String, f64>>,
) -> PyResult<Settings> {
    let mode = Mode::parse(mode).map_err(|r| invalid("mode", r))?;
    let length = RunLength::fixed(duration).map_err(refused)?;
    let mut full = mode.default_scale();
    if let Some(scale) = scale {
        let n = mode.action_len();
        if scale.len() != n {
            return Err(invalid("scale", format!("must have {n} values in this mode (got {})", scale.len())));
        }
        if let Some(bad) = scale.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(invalid("scale", format!("must be finite and at least 0 (got {bad})")));
        }
        full[..n].copy_from_slice(&scale);
    }
    let mut w = Weights::default();
    for (name, value) in weights.unwrap_or_default() {
        let slot = match name.as_str() {
            "tracking" => &mut w.tracking,
            "picks" => &mut w.picks,
            "effort" => &mut w.effort,
            "failure" => &mut w.failure,
            _ => {
                return Err(invalid(
                    &format!("weights.{name}"),
                    "is not a term (tracking, picks, effort, failure)",
                ));
            }
        };
        if !value.is_finite() {
            return Err(invalid(&format!("weights.{name}"), format!("must be finite (got {value})")));
        }
        *slot = value;
    }
    Ok(Settings { mode, scale: full, weights: w, length })
}

/// An action from Python (any 1-D sequence of numbers) as `n` finite values; `field` names it.
pub(crate) fn take_action(field: &str, value: &Bound<'_, PyAny>, n: usize, out: &mut [f64]) -> PyResult<()> {
    if let Ok(a) = value.extract::<PyReadonlyArray1<'_, f32>>() {
        return checked(field, a.as_slice()?.iter().map(|v| f64::from(*v)), n, out);
    }
    if let Ok(a) = value.extract::<PyReadonlyArray1<'_, f64>>() {
        return checked(field, a.as_slice()?.iter().copied(), n, out);
    }
    let values: Vec<f64> = value
        .extract()
        .map_err(|_| invalid(field, format!("must be a sequence of {n} numbers (shape ({n},))")))?;
    checked(field, values.into_iter(), n, out)
}

fn checked(
    field: &str,
    values: impl ExactSizeIterator<Item = f64>,
    n: usize,
    out: &mut [f64],
) -> PyResult<()> {
    if values.len() != n {
        return Err(invalid(field, format!("must have shape ({n},) (got {} values)", values.len())));
    }
    for (i, (o, v)) in out.iter_mut().zip(values).enumerate() {
        if !v.is_finite() {
            return Err(invalid(field, format!("must be finite (got {v} at index {i})")));
        }
        *o = v;
    }
    Ok(())
}

/// The reward's terms, as `info` gives them.
pub(crate) fn terms<'py>(py: Python<'py>, r: &Reward) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("tracking", r.tracking)?;
    d.set_item("picks", r.picks)?;
    d.set_item("effort", r.effort)?;
    d.set_item("failure", r.failure)?;
    Ok(d)
}

/// One chain flying the swoop as a learning task: `SwoopTask(config=None, *, mode="corrections",
/// duration=100.0, scale=None, weights=None)`. What `mluas.gym.SwoopEnv` steps.
#[pyclass(module = "mluas", frozen)]
pub struct SwoopTask {
    base: ScenarioConfig,
    inner: Mutex<Task>,
}

impl SwoopTask {
    fn lock(&self) -> PyResult<MutexGuard<'_, Task>> {
        self.inner.lock().map_err(|_| PyRuntimeError::new_err("this task panicked in a step: make a new one"))
    }
}

fn observation<'py>(py: Python<'py>, task: &Task) -> Bound<'py, PyArray1<f32>> {
    let mut obs = [0f32; OBS];
    task.observe(&mut obs);
    PyArray1::from_slice(py, &obs)
}

#[pymethods]
impl SwoopTask {
    #[new]
    #[pyo3(signature = (config=None, *, mode="corrections", duration=100.0, scale=None, weights=None))]
    fn new(
        config: Option<&str>,
        mode: &str,
        duration: f64,
        scale: Option<Vec<f64>>,
        weights: Option<BTreeMap<String, f64>>,
    ) -> PyResult<Self> {
        let base = scenario(config, None)?;
        let task = Task::new(base.clone(), settings(mode, duration, scale, weights)?).map_err(refused)?;
        Ok(Self { base, inner: Mutex::new(task) })
    }

    /// The length of an action.
    #[getter]
    fn action_len(&self) -> PyResult<usize> {
        Ok(self.lock()?.settings().mode.action_len())
    }

    /// The control period: the sim time of one step, s.
    #[getter]
    fn period(&self) -> f64 {
        self.base.control_period
    }

    /// Starts a new episode from rest: the config with `options` (a JSON object of its keys,
    /// merged over it) and `seed` for its noise, wind and tracker. Returns the observation.
    #[pyo3(signature = (seed=None, options=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
        options: Option<&str>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let cfg = episode(&self.base, options)?;
        let mut task = self.lock()?;
        task.reset(reseeded(cfg, seed)?).map_err(refused)?;
        Ok(observation(py, &task))
    }

    /// One control tick with `action`: `(observation, reward, terminated, truncated, info)`, the
    /// info holding the reward's terms, the objects `picked`, `t`, the `phase` and, at the end,
    /// the `exit`.
    fn step<'py>(&self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        let mut task = self.lock()?;
        let n = task.settings().mode.action_len();
        let mut a = [0.0; 8];
        take_action("action", action, n, &mut a[..n])?;
        if task.simulation().exit().is_some() {
            return Err(PyRuntimeError::new_err("the episode has ended: reset() before step()"));
        }
        let out: Outcome = task.step(&a[..n]);
        let info = terms(py, &out.reward)?;
        let sim = task.simulation();
        info.set_item("picked", out.picked)?;
        info.set_item("t", sim.plant().time())?;
        info.set_item("phase", sim.phase().name())?;
        if let Some(exit) = sim.exit() {
            info.set_item("exit", json(py, exit)?)?;
        }
        let obs = observation(py, &task);
        (obs, out.reward.total(), out.terminated, out.truncated, info).into_pyobject(py)
    }

    /// The state now, as `Simulation.state()` gives it.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        crate::simulation::state(py, &self.lock()?.simulation().sample())
    }

    /// The side view now as an RGB image (`height` × `width` × 3, uint8).
    #[pyo3(signature = (width=640, height=360))]
    fn render<'py>(&self, py: Python<'py>, width: u32, height: u32) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let task = self.lock()?;
        let pixels = crate::render::side_view(task.simulation(), width, height)
            .map_err(|r| invalid("width, height", r))?;
        let (h, w) = (height as usize, width as usize);
        PyArray1::from_vec(py, pixels).reshape([h, w, 3])
    }
}

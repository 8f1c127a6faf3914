//! `SwoopBatch`: N chains flying the learning task together, stepped in Rust on a pool of threads
//! with the GIL released; what `mluas.gym.SwoopVectorEnv` steps. Autoreset is Gymnasium's
//! next-step mode: a chain whose episode ended is reset by the next `step`, which ignores its
//! action and gives its first observation (reward 0, neither terminated nor truncated).

use std::collections::BTreeMap;

use mluas_sim::scenario::ScenarioConfig;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use rayon::prelude::*;
use std::sync::Mutex;

use crate::config::{episode, invalid, refused, reseeded, scenario};
use crate::env::settings;
use crate::task::{OBS, Outcome, Task};

/// Most chains in one batch.
pub const MAX_CHAINS: usize = 65_536;

/// One chain of the batch and its episode bookkeeping.
struct Chain {
    task: Task,
    cfg: ScenarioConfig,
    /// The seed of the next episode this chain starts by itself.
    next_seed: u64,
    /// Its episode ended in the last step: the next step resets it.
    ended: bool,
}

impl Chain {
    fn restart(&mut self) -> Result<(), mluas_sim::scenario::ConfigError> {
        let seed = self.next_seed;
        self.next_seed = following(seed);
        let mut cfg = self.cfg.clone();
        cfg.reseed(seed);
        self.task.reset(cfg)
    }
}

/// The seed after `seed` (SplitMix64, within JSON's exact integers).
fn following(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) & mluas_sim::wind::MAX_SEED
}

struct Inner {
    chains: Vec<Chain>,
    pool: rayon::ThreadPool,
    actions: Vec<f64>,
    outcomes: Vec<Outcome>,
}

/// `SwoopBatch(num_envs, config=None, *, mode="corrections", duration=100.0, scale=None,
/// weights=None, threads=None)`: `num_envs` chains of the same scenario stepped together on
/// `threads` threads (none: one per core).
#[pyclass(module = "mluas", frozen)]
pub struct SwoopBatch {
    base: ScenarioConfig,
    n: usize,
    action_len: usize,
    threads: usize,
    inner: Mutex<Inner>,
}

#[pymethods]
impl SwoopBatch {
    #[new]
    #[pyo3(signature = (num_envs, config=None, *, mode="corrections", duration=100.0, scale=None, weights=None, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        config: Option<&str>,
        mode: &str,
        duration: f64,
        scale: Option<Vec<f64>>,
        weights: Option<BTreeMap<String, f64>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        if !(1..=MAX_CHAINS).contains(&num_envs) {
            return Err(invalid("num_envs", format!("must be 1 to {MAX_CHAINS} (got {num_envs})")));
        }
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        let threads = threads.unwrap_or(cores);
        if !(1..=256).contains(&threads) {
            return Err(invalid("threads", format!("must be 1 to 256 (got {threads})")));
        }
        let base = scenario(config, None)?;
        let settings = settings(mode, duration, scale, weights)?;
        let chains = (0..num_envs)
            .map(|_| {
                let task = Task::new(base.clone(), settings).map_err(refused)?;
                Ok(Chain { task, cfg: base.clone(), next_seed: 0, ended: false })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("mluas-batch-{i}"))
            .build()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let action_len = settings.mode.action_len();
        let inner = Inner {
            chains,
            pool,
            actions: vec![0.0; num_envs * action_len],
            outcomes: vec![Outcome::default(); num_envs],
        };
        Ok(Self { base, n: num_envs, action_len, threads, inner: Mutex::new(inner) })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.n
    }

    #[getter]
    fn action_len(&self) -> usize {
        self.action_len
    }

    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// Starts every chain's episode: chain i with `seeds[i]` (its later episodes follow from
    /// it) and the config with `options` (JSON, merged over it). Returns the observations (N × 54).
    #[pyo3(signature = (seeds, options=None))]
    #[allow(clippy::needless_pass_by_value)] // PyO3 hands a Python list over as a Vec
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Vec<u64>,
        options: Option<&str>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        if seeds.len() != self.n {
            return Err(invalid(
                "seeds",
                format!("must have one seed a chain ({}; got {})", self.n, seeds.len()),
            ));
        }
        let cfg = episode(&self.base, options)?;
        for &seed in &seeds {
            reseeded(cfg.clone(), Some(seed))?;
        }
        let mut guard = self.lock()?;
        let inner = &mut *guard;
        let mut obs = vec![0f32; self.n * OBS];
        let result: Result<(), _> = py.detach(|| {
            inner.pool.install(|| {
                inner.chains.par_iter_mut().zip(obs.par_chunks_mut(OBS)).zip(&seeds).try_for_each(
                    |((chain, obs), &seed)| {
                        chain.cfg = cfg.clone();
                        chain.next_seed = seed;
                        chain.ended = false;
                        chain.restart()?;
                        chain.task.observe(obs);
                        Ok::<_, mluas_sim::scenario::ConfigError>(())
                    },
                )
            })
        });
        result.map_err(refused)?;
        PyArray1::from_vec(py, obs).reshape([self.n, OBS])
    }

    /// One control tick of every chain with `actions` (N × the action's length, finite):
    /// `(observations, rewards, terminated, truncated, info)`, the info holding each term of the
    /// reward and the objects `picked` as arrays of N.
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        let mut guard = self.lock()?;
        let inner = &mut *guard;
        self.take_actions(actions, &mut inner.actions)?;
        let k = self.action_len;
        let Inner { chains, pool, actions, outcomes } = inner;
        // A new buffer each step, filled by the pool and handed to numpy without a copy.
        let mut obs = vec![0f32; self.n * OBS];
        let restarted: Result<(), _> = py.detach(|| {
            pool.install(|| {
                chains
                    .par_iter_mut()
                    .zip(actions.par_chunks(k))
                    .zip(obs.par_chunks_mut(OBS))
                    .zip(outcomes.par_iter_mut())
                    .with_min_len(16)
                    .try_for_each(|(((chain, action), obs), out)| {
                        if chain.ended {
                            chain.ended = false;
                            chain.restart()?;
                            *out = Outcome::default();
                        } else {
                            *out = chain.task.step(action);
                            chain.ended = out.terminated || out.truncated;
                        }
                        chain.task.observe(obs);
                        Ok::<_, mluas_sim::scenario::ConfigError>(())
                    })
            })
        });
        restarted.map_err(refused)?;
        let column = |f: fn(&Outcome) -> f64| PyArray1::from_iter(py, outcomes.iter().map(f));
        let info = PyDict::new(py);
        info.set_item("tracking", column(|o| o.reward.tracking))?;
        info.set_item("picks", column(|o| o.reward.picks))?;
        info.set_item("effort", column(|o| o.reward.effort))?;
        info.set_item("failure", column(|o| o.reward.failure))?;
        info.set_item("picked", PyArray1::from_iter(py, outcomes.iter().map(|o| o.picked)))?;
        let obs = PyArray1::from_vec(py, obs).reshape([self.n, OBS])?;
        let rewards = column(|o| o.reward.total());
        let terminated = PyArray1::from_iter(py, outcomes.iter().map(|o| o.terminated));
        let truncated = PyArray1::from_iter(py, outcomes.iter().map(|o| o.truncated));
        (obs, rewards, terminated, truncated, info).into_pyobject(py)
    }
}

impl SwoopBatch {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Inner>> {
        self.inner
            .lock()
            .map_err(|_| PyRuntimeError::new_err("this batch panicked in a step: make a new one"))
    }

    /// `actions` (N × k, float32 or float64) into `out`, checked: a wrong shape or a value that
    /// is not finite is refused naming `actions[i]`, and nothing is stepped.
    fn take_actions(&self, actions: &Bound<'_, PyAny>, out: &mut [f64]) -> PyResult<()> {
        if let Ok(a) = actions.extract::<PyReadonlyArray2<'_, f32>>() {
            let a = a.as_array();
            return self.copy(a.shape(), a.iter().map(|v| f64::from(*v)), out);
        }
        if let Ok(a) = actions.extract::<PyReadonlyArray2<'_, f64>>() {
            let a = a.as_array();
            return self.copy(a.shape(), a.iter().copied(), out);
        }
        let (n, k) = (self.n, self.action_len);
        Err(invalid("actions", format!("must be a numpy array of float32 or float64 of shape ({n}, {k})")))
    }

    fn copy(&self, shape: &[usize], values: impl Iterator<Item = f64>, out: &mut [f64]) -> PyResult<()> {
        let (n, k) = (self.n, self.action_len);
        if shape != [n, k] {
            return Err(invalid("actions", format!("must have shape ({n}, {k}) (got {shape:?})")));
        }
        for (at, (o, v)) in out.iter_mut().zip(values).enumerate() {
            if !v.is_finite() {
                let (i, j) = (at / k, at % k);
                return Err(invalid(
                    &format!("actions[{i}]"),
                    format!("must be finite (got {v} at index {j})"),
                ));
            }
            *o = v;
        }
        Ok(())
    }
}

//! mluas-python: the pure core `mluas-sim` in Python, as the native module `mluas._native` of the
//! `mluas` package (PyO3, built by maturin when `pip install ./clients/python` installs it).
//!
//! **What it owns:** the crossing between Python and the core. A scenario comes from the server's
//! TOML with the server's validation ([`config`]); a simulation is stepped, reset and read from
//! Python ([`simulation`]); a headless run and the model at one state are one call each ([`run`]);
//! the swoop as a learning task ([`task`]) is stepped one chain at a time ([`env`], drawn by
//! [`render`]) or many on threads ([`batch`]).
//! Every number from Python is checked on the way in, and a refusal is a Python exception naming
//! the field; the calls that step many times release the GIL. **What it must not touch:** the
//! physics and control, which are `mluas-sim`'s.

use pyo3::prelude::*;

mod arrays;
mod batch;
mod config;
mod env;
mod render;
mod run;
mod simulation;
mod task;

/// The module `mluas._native` (re-exported by `mluas`).
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ConfigError", m.py().get_type::<config::ConfigError>())?;
    m.add_class::<simulation::Simulation>()?;
    m.add_class::<env::SwoopTask>()?;
    m.add_class::<batch::SwoopBatch>()?;
    m.add("OBSERVATION", task::OBSERVATION.to_vec())?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add_function(wrap_pyfunction!(run::inspect, m)?)?;
    m.add_function(wrap_pyfunction!(run::allocate, m)?)?;
    Ok(())
}

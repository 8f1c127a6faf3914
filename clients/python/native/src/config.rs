//! A scenario from Python: the server's configuration file (its TOML, its fields, its validation),
//! and the Python exceptions a refusal becomes.

use mluas_sim::scenario::{SERVICE_TABLES, ScenarioConfig};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pyo3::create_exception!(
    mluas,
    ConfigError,
    PyValueError,
    "A scenario the server would refuse. `field` names the key at fault as the file spells it \
     (`mission.altitude`; None when the TOML itself is wrong) and `rule` says what it must be."
);

/// The scenario of `toml` (a server's configuration file as text; its service tables such as
/// `[http]` are left out; none: the paper's), with `seed` for its noise, wind and tracker if
/// given, validated as `serve` and `run` validate it.
pub(crate) fn scenario(toml: Option<&str>, seed: Option<u64>) -> PyResult<ScenarioConfig> {
    let cfg = match toml {
        None => ScenarioConfig::default(),
        Some(text) => parse(text)?,
    };
    let cfg = reseeded(cfg, seed)?;
    cfg.validate().map_err(refused)?;
    Ok(cfg)
}

/// `cfg` with `seed` for its noise, wind and tracker, if given (at most 2^53 − 1, a number every
/// JSON reader reads exactly).
pub(crate) fn reseeded(mut cfg: ScenarioConfig, seed: Option<u64>) -> PyResult<ScenarioConfig> {
    if let Some(seed) = seed {
        if seed > mluas_sim::wind::MAX_SEED {
            return Err(invalid("seed", format!("must be at most 2^53 - 1 (got {seed})")));
        }
        cfg.reseed(seed);
    }
    Ok(cfg)
}

/// `base` with `overlay` (a JSON object of the config file's tables and keys, as TOML would give
/// them) merged over it key by key, validated as [`scenario`] validates: how an environment's
/// `reset(options=...)` changes one episode.
pub(crate) fn overlaid(base: &ScenarioConfig, overlay: &str) -> PyResult<ScenarioConfig> {
    let overlay: serde_json::Value =
        serde_json::from_str(overlay).map_err(|e| error(Some("options".into()), e.to_string()))?;
    if !overlay.is_object() {
        return Err(error(Some("options".into()), "must be a table of the config's keys".into()));
    }
    let mut value = serde_json::to_value(base).map_err(|e| error(None, e.to_string()))?;
    merge(&mut value, overlay);
    let cfg: ScenarioConfig = serde_path_to_error::deserialize(value).map_err(|e| {
        let field = e.path().to_string();
        error((field != ".").then_some(field), e.inner().to_string())
    })?;
    cfg.validate().map_err(refused)?;
    Ok(cfg)
}

/// The config of an episode: `base`, with `options` (JSON) merged over it if given.
pub(crate) fn episode(base: &ScenarioConfig, options: Option<&str>) -> PyResult<ScenarioConfig> {
    options.map_or_else(|| Ok(base.clone()), |o| overlaid(base, o))
}

/// `overlay` over `base`: tables merge key by key, anything else replaces.
fn merge(base: &mut serde_json::Value, overlay: serde_json::Value) {
    match (base, overlay) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                merge(b.entry(k).or_insert(serde_json::Value::Null), v);
            }
        }
        (b, o) => *b = o,
    }
}

fn parse(text: &str) -> PyResult<ScenarioConfig> {
    // Not TOML: the parser's whole message, which shows the line at fault.
    let mut table: toml::Table = toml::from_str(text).map_err(|e| error(None, e.to_string()))?;
    for name in SERVICE_TABLES {
        table.remove(name);
    }
    table.try_into().map_err(|e: toml::de::Error| error(None, e.message().to_string()))
}

/// A [`mluas_sim::scenario::ConfigError`] as a Python [`ConfigError`], its field as the file
/// spells it (`mission.altitude`, as the server says it; by value: it is what `map_err` hands over).
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn refused(e: mluas_sim::scenario::ConfigError) -> PyErr {
    let field = match &e {
        mluas_sim::scenario::ConfigError::Mission(m) => format!("mission.{}", m.field),
        other => other.field(),
    };
    error(Some(field), e.rule())
}

/// A [`ConfigError`] with `field` and `rule` (its message: `field: rule`).
fn error(field: Option<String>, rule: String) -> PyErr {
    let message = field.as_ref().map_or_else(|| rule.clone(), |f| format!("{f}: {rule}"));
    Python::attach(|py| {
        let err = ConfigError::new_err(message);
        let value = err.value(py);
        // Setting an attribute on a fresh exception cannot fail but for memory.
        let _ = value.setattr("field", field);
        let _ = value.setattr("rule", rule);
        err
    })
}

/// A value refused by `rule` as a Python `ValueError` naming `field`.
pub(crate) fn invalid(field: &str, rule: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{field}: {rule}"))
}

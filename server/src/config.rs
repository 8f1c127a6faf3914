//! The configuration file: one TOML document for everything. Today it holds the scenario
//! (top-level keys `dt`, `control_period`, `controller`, `capture_radius` and the tables `[plant]`,
//! `[aismc]`, `[pd]`, `[allocation]`, `[attitude]`, `[mission]`, `[timing]`, `[limits]`, `[noise]`);
//! every key is optional and defaults to the paper scenario. Unknown keys are errors.

use std::path::Path;

use crate::sim::scenario::ScenarioConfig;

/// Reads and validates a configuration file; `None` gives the defaults.
pub fn load(path: Option<&Path>) -> anyhow::Result<ScenarioConfig> {
    let cfg = match path {
        None => ScenarioConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))?;
            parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
    };
    Ok(cfg)
}

/// Parses and validates a configuration document.
pub fn parse(text: &str) -> anyhow::Result<ScenarioConfig> {
    let cfg: ScenarioConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", e.message()))?;
    cfg.validate()?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::control::ControllerKind;

    #[test]
    fn partial_files_override_defaults_and_errors_name_the_field() {
        let cfg = parse("controller = \"pd\"\n[mission]\ncruise_speed = 0.5\n[plant]\nm_r = 0.7\n").unwrap();
        assert_eq!(cfg.controller, ControllerKind::Pd);
        assert_eq!(cfg.mission.cruise_speed, 0.5);
        assert_eq!(cfg.mission.altitude, 7.0);
        assert_eq!(cfg.plant.m_r, 0.7);
        assert!(parse("[plant]\nm_r = -1\n").unwrap_err().to_string().contains("plant.m_r"));
        assert!(
            parse("[aismc]\nlambda = [2, 2, 0, 2, 2]\n").unwrap_err().to_string().contains("aismc.lambda[2]")
        );
        assert!(parse("[mission]\nspeed = 1\n").unwrap_err().to_string().contains("unknown field `speed`"));
        assert!(parse("control_period = 0.0015\n").unwrap_err().to_string().contains("control_period"));
    }
}

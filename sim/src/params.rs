//! Physical parameters of the ML-UAS (paper Table I), their validation and their TOML form.
//!
//! Every field keeps the paper's symbol. Payload masses `m_p` are the masses of the objects the three
//! hooks carry once they have acquired them; the plant itself starts with empty hooks unless told
//! otherwise (see [`crate::plant`]).

use serde::{Deserialize, Serialize};

/// Physical parameters of the chain. Defaults are Table I of the paper, plus the air (ρ and the
/// bodies' drag areas, which the paper does not have).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// m_r: mass of one MAV (rotorcraft), kg (Table I: 0.62).
    pub m_r: f64,
    /// I_r: pitch inertia of one MAV, kg m² (Table I: 0.253).
    #[serde(rename = "I_r")]
    pub i_r: f64,
    /// m_l: mass of one link, kg (Table I: 0.1).
    pub m_l: f64,
    /// I_l: inertia of one link about its centre, kg m² (Table I: 0.0125).
    #[serde(rename = "I_l")]
    pub i_l: f64,
    /// l_l: length of one link, m (Table I: 1).
    pub l_l: f64,
    /// g: gravitational acceleration, m/s² (Table I: 9.81).
    pub g: f64,
    /// m_pj: mass of the object carried by hook j, kg (Table I: 0.3, 0.3, 0.4).
    pub m_p: [f64; 3],
    /// l_pj: length of pendulum j, link centre to payload, m (Table I: 0.5; ERRATA §11).
    pub l_p: [f64; 3],
    /// γ_j: payload–link friction coefficient, N m s/rad (Table I: 0.035; ERRATA §5, §11).
    pub gamma: [f64; 3],
    /// ρ: air density, kg/m³ (ISA sea level: 1.225). Not in the paper, whose chain flies in vacuum.
    pub rho: f64,
    /// (C_d A) of one MAV, m²: C_d ≈ 1 over the ≈ 0.03 m² a 0.45 m quadrotor shows edge-on. Drag
    /// ½ ρ C_d A |v_rel| v_rel acts at the MAV's centre (not in the paper: set 0 for its vacuum).
    pub cda_mav: f64,
    /// (C_d A) of one link, m²: a 1 m tube of 20 mm, C_d ≈ 1.2 broadside, at its centre.
    pub cda_link: f64,
    /// (C_d A) of one carried object, m²: a 0.1 m sphere, C_d ≈ 0.47 (an empty hook has none).
    pub cda_payload: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            m_r: 0.62,
            i_r: 0.253,
            m_l: 0.1,
            i_l: 0.0125,
            l_l: 1.0,
            g: 9.81,
            m_p: [0.3, 0.3, 0.4],
            l_p: [0.5, 0.5, 0.5],
            gamma: [0.035, 0.035, 0.035],
            rho: 1.225,
            cda_mav: 0.03,
            cda_link: 0.024,
            cda_payload: 0.0037,
        }
    }
}

/// A parameter that failed validation, or a name that is not a parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {rule}")]
pub struct ParamError {
    /// The parameter's name as the user spells it (`m_r`, `m_p2`, ...).
    pub field: String,
    /// The rule it broke, with the offending value.
    pub rule: String,
}

/// What a parameter must satisfy.
#[derive(Clone, Copy)]
enum Rule {
    Positive,
    NonNegative,
}

/// The flat parameter names accepted by [`PlantParams::set`], in the order of Table I.
pub const PARAM_NAMES: [&str; 19] = [
    "m_r",
    "I_r",
    "m_l",
    "I_l",
    "l_l",
    "g",
    "m_p1",
    "m_p2",
    "m_p3",
    "l_p1",
    "l_p2",
    "l_p3",
    "gamma1",
    "gamma2",
    "gamma3",
    "rho",
    "cda_mav",
    "cda_link",
    "cda_payload",
];

impl PlantParams {
    /// The parameter called `name` (one of [`PARAM_NAMES`]) with the rule it obeys.
    fn slot(&mut self, name: &str) -> Option<(&mut f64, Rule)> {
        use Rule::*;
        let hook = |s: &str| match s {
            "1" => Some(0),
            "2" => Some(1),
            "3" => Some(2),
            _ => None,
        };
        Some(match name {
            "m_r" => (&mut self.m_r, Positive),
            "I_r" => (&mut self.i_r, Positive),
            "m_l" => (&mut self.m_l, Positive),
            "I_l" => (&mut self.i_l, Positive),
            "l_l" => (&mut self.l_l, Positive),
            "g" => (&mut self.g, Positive),
            "rho" => (&mut self.rho, NonNegative),
            "cda_mav" => (&mut self.cda_mav, NonNegative),
            "cda_link" => (&mut self.cda_link, NonNegative),
            "cda_payload" => (&mut self.cda_payload, NonNegative),
            _ => {
                if let Some(j) = name.strip_prefix("m_p").and_then(hook) {
                    (&mut self.m_p[j], NonNegative)
                } else if let Some(j) = name.strip_prefix("l_p").and_then(hook) {
                    (&mut self.l_p[j], Positive)
                } else if let Some(j) = name.strip_prefix("gamma").and_then(hook) {
                    (&mut self.gamma[j], NonNegative)
                } else {
                    return None;
                }
            }
        })
    }

    /// Reads the parameter called `name` (one of [`PARAM_NAMES`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        let mut copy = *self;
        copy.slot(name).map(|(v, _)| *v)
    }

    /// Sets the parameter called `name` (one of [`PARAM_NAMES`]) after checking its rule.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        let Some((slot, rule)) = self.slot(name) else {
            return Err(ParamError {
                field: name.to_string(),
                rule: format!("unknown parameter; expected one of {}", PARAM_NAMES.join(", ")),
            });
        };
        check(name, value, rule)?;
        *slot = value;
        Ok(())
    }

    /// Checks every field: finite, and positive where a zero would be unphysical
    /// (payload masses and friction may be zero).
    pub fn validate(&self) -> Result<(), ParamError> {
        let mut copy = *self;
        for name in PARAM_NAMES {
            let (v, rule) = copy.slot(name).expect("every listed name has a slot");
            check(name, *v, rule)?;
        }
        Ok(())
    }
}

/// The largest value any parameter may take (in its SI unit: kg, kg m², m, m/s², N m s/rad), so
/// that products of parameters in the model stay far from overflow.
pub const MAX_PARAM: f64 = 1e4;

fn check(name: &str, v: f64, rule: Rule) -> Result<(), ParamError> {
    let fail = |rule: &str| Err(ParamError { field: name.to_string(), rule: format!("{rule} (got {v})") });
    if !v.is_finite() {
        return fail("must be a finite number");
    }
    match rule {
        Rule::Positive if v <= 0.0 => fail("must be positive"),
        Rule::NonNegative if v < 0.0 => fail("must not be negative"),
        _ if v > MAX_PARAM => fail(&format!("must be at most {MAX_PARAM}")),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `[plant]`-style TOML table (missing fields take Table I values), validated, as the
    /// configuration file reads it.
    fn from_toml(text: &str) -> Result<PlantParams, ParamError> {
        let p: PlantParams = toml::from_str(text)
            .map_err(|e| ParamError { field: "plant".into(), rule: e.message().to_string() })?;
        p.validate()?;
        Ok(p)
    }

    #[test]
    fn defaults_are_table_one_and_valid() {
        let p = PlantParams::default();
        p.validate().unwrap();
        assert_eq!(p.get("m_p3"), Some(0.4));
        assert_eq!(p.get("I_r"), Some(0.253));
    }

    #[test]
    fn set_checks_names_and_rules() {
        let mut p = PlantParams::default();
        p.set("gamma2", 0.0).unwrap();
        assert_eq!(p.gamma[1], 0.0);
        let e = p.set("m_r", -1.0).unwrap_err();
        assert_eq!(e.field, "m_r");
        assert!(e.rule.contains("positive"), "{e}");
        let e = p.set("l_p4", 1.0).unwrap_err();
        assert!(e.rule.contains("unknown parameter"), "{e}");
        assert!(p.set("g", f64::NAN).unwrap_err().rule.contains("finite"));
        assert!(p.set("m_l", 1e308).unwrap_err().rule.contains("at most"));
    }

    #[test]
    fn toml_loads_partial_tables_and_names_bad_fields() {
        let p = from_toml("m_r = 0.7\nm_p = [0.1, 0.2, 0.3]\n").unwrap();
        assert_eq!(p.m_r, 0.7);
        assert_eq!(p.m_p, [0.1, 0.2, 0.3]);
        assert_eq!(p.l_l, 1.0);
        let e = from_toml("l_p = [0.5, -0.5, 0.5]").unwrap_err();
        assert_eq!(e.field, "l_p2");
        let e = from_toml("mass = 1").unwrap_err();
        assert!(e.rule.contains("unknown field"), "{e}");
    }
}

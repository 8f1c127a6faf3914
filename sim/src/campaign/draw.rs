//! A parameter's distribution, checked against the base scenario before anything runs: its paths
//! name values of the scenario, it has exactly one distribution and its numbers make sense, and
//! the fields it derives are numbers.

use serde_json::Value;

use super::spec::{Parameter, TruncatedNormal};
use super::{MAX_PARAMETERS, MAX_VALUES, bad};
use crate::scenario::ConfigError;

/// A parameter's distribution, checked.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Draw {
    Uniform(f64, f64),
    Normal(TruncatedNormal),
    Choice(Vec<Value>),
    Grid(Vec<Value>),
}

/// One segment of a path: a name, and an index into it if it is a list.
fn segments(path: &str) -> Option<Vec<(&str, Option<usize>)>> {
    path.split('.')
        .map(|seg| match seg.split_once('[') {
            None if !seg.is_empty() => Some((seg, None)),
            Some((name, rest)) if !name.is_empty() => {
                let index = rest.strip_suffix(']')?.parse().ok()?;
                Some((name, Some(index)))
            }
            _ => None,
        })
        .collect()
}

/// The value at `path` in `tree`, for changing it.
pub(super) fn slot<'a>(tree: &'a mut Value, path: &str) -> Option<&'a mut Value> {
    let mut at = tree;
    for (name, index) in segments(path)? {
        at = at.as_object_mut()?.get_mut(name)?;
        if let Some(k) = index {
            at = at.as_array_mut()?.get_mut(k)?;
        }
    }
    Some(at)
}

impl Parameter {
    /// Parameter `k`'s distribution, checked against the base scenario's value `tree`.
    pub(super) fn draw(&self, k: usize, tree: &Value) -> Result<Draw, ConfigError> {
        let field = |f: &str| format!("parameters[{k}].{f}");
        let p = self;
        if p.path.all().is_empty() || p.path.all().len() > MAX_PARAMETERS {
            return Err(bad(field("path"), format!("must name 1 to {MAX_PARAMETERS} fields")));
        }
        let mut probe = tree.clone();
        let mut numeric = true;
        for path in p.path.all() {
            let Some(leaf) = slot(&mut probe, path) else {
                return Err(bad(field("path"), format!("`{path}` is not a field of the scenario")));
            };
            if !(leaf.is_number() || leaf.is_string()) {
                return Err(bad(field("path"), format!("`{path}` is a table or a list, not a value")));
            }
            numeric &= leaf.is_number();
        }
        let draw = p.distribution(&field)?;
        p.check_derived(k, &mut probe, numeric)?;
        if matches!(draw, Draw::Uniform(..) | Draw::Normal(_)) && !numeric {
            return Err(bad(
                field("path"),
                format!("`{}` is a name: vary it with choice or grid", p.column()),
            ));
        }
        Ok(draw)
    }

    /// The one distribution given, its numbers checked.
    fn distribution(&self, field: &dyn Fn(&str) -> String) -> Result<Draw, ConfigError> {
        let p = self;
        let given = [p.uniform.is_some(), p.normal.is_some(), p.choice.is_some(), p.grid.is_some()];
        if given.iter().filter(|&&g| g).count() != 1 {
            return Err(bad(field("path"), "give exactly one of uniform, normal, choice, grid"));
        }
        if let Some([lo, hi]) = p.uniform {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(bad(field("uniform"), format!("need finite lo < hi (got [{lo}, {hi}])")));
            }
            return Ok(Draw::Uniform(lo, hi));
        }
        if let Some(n) = p.normal {
            let finite = [n.mean, n.std, n.min, n.max].iter().all(|v| v.is_finite());
            if !(finite && n.std > 0.0 && n.min < n.max) {
                return Err(bad(field("normal"), "need finite values, std > 0 and min < max"));
            }
            // Rejection must end: keep at least 1e-4 of the mass inside [min, max].
            let z = |x: f64| (x - n.mean) / n.std;
            if z(n.max) < -3.7 || z(n.min) > 3.7 {
                return Err(bad(field("normal"), "[min, max] lies more than 3.7 std from the mean"));
            }
            return Ok(Draw::Normal(n));
        }
        let (name, values) = match (&p.choice, &p.grid) {
            (Some(v), _) => ("choice", v),
            (_, Some(v)) => ("grid", v),
            _ => unreachable!("one distribution given"),
        };
        if values.is_empty() || values.len() > MAX_VALUES {
            return Err(bad(field(name), format!("must list 1 to {MAX_VALUES} values")));
        }
        if let Some(v) = values.iter().find(|v| !(v.is_number() || v.is_string())) {
            return Err(bad(field(name), format!("values must be numbers or names (got {v})")));
        }
        Ok(if name == "grid" { Draw::Grid(values.clone()) } else { Draw::Choice(values.clone()) })
    }

    /// The fields parameter `k` derives: numbers of the scenario, from a numeric parameter, with
    /// finite scale and offset.
    fn check_derived(&self, k: usize, probe: &mut Value, numeric: bool) -> Result<(), ConfigError> {
        if self.derived.len() > MAX_PARAMETERS {
            return Err(bad(format!("parameters[{k}].derived"), format!("at most {MAX_PARAMETERS} fields")));
        }
        for (i, d) in self.derived.iter().enumerate() {
            let at = format!("parameters[{k}].derived[{i}]");
            if !slot(probe, &d.path).is_some_and(|v| v.is_number()) {
                return Err(bad(
                    format!("{at}.path"),
                    format!("`{}` is not a number of the scenario", d.path),
                ));
            }
            if !(d.scale.is_finite() && d.offset.is_finite()) {
                return Err(bad(format!("{at}.scale"), "scale and offset must be finite numbers"));
            }
            if !numeric {
                return Err(bad(format!("{at}.path"), "only a numeric parameter derives fields"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::ScenarioConfig;

    fn parameter(text: &str) -> Parameter {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn a_distribution_is_checked_against_the_base_and_named_by_its_index() {
        let tree = serde_json::to_value(ScenarioConfig::default()).unwrap();
        let d = parameter("path = \"wind.mean_speed\"\nuniform = [0, 4]\n").draw(0, &tree).unwrap();
        assert_eq!(d, Draw::Uniform(0.0, 4.0));
        let e = parameter("path = \"wind.mean_speed\"\nuniform = [4, 0]\n").draw(2, &tree).unwrap_err();
        assert_eq!(e.field(), "parameters[2].uniform");
        let e = parameter("path = \"controller\"\nuniform = [0, 1]\n").draw(0, &tree).unwrap_err();
        assert!(e.rule().contains("is a name"), "{e}");
        let e = parameter("path = \"plant\"\ngrid = [1]\n").draw(0, &tree).unwrap_err();
        assert!(e.rule().contains("a table or a list"), "{e}");
        let mut tree = tree;
        assert!(slot(&mut tree, "mission.object_masses[1]").is_some_and(|v| v.is_number()));
        assert!(slot(&mut tree, "mission.object_masses[9]").is_none());
    }
}

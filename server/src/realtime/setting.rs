//! A change that one settable parameter asks of the loop, the same whichever interface's parameter
//! it is (MAVLink's PARAM_SET, Foxglove's setParameters): a mission re-plan, a new pace, a new wind.

use mluas_protocol::MissionRequest;
use mluas_protocol::disturbance::WindConfig;

use super::{Command, Handle, Pace, RequestError};

/// What setting a parameter asks of the loop.
#[derive(Debug, Clone, PartialEq)]
pub enum Setting {
    /// Re-plan (or start) the mission with these fields changed.
    Mission(Box<MissionRequest>),
    /// Run at this many sim seconds per wall second.
    TimeScale(f64),
    /// Blow this wind.
    Wind(WindConfig),
}

impl Setting {
    /// The mission in force with the fields `f` sets changed.
    pub fn mission(f: impl FnOnce(&mut MissionRequest)) -> Self {
        let mut r = MissionRequest::default();
        f(&mut r);
        Setting::Mission(Box::new(r))
    }
}

impl Handle {
    /// Asks the loop for `setting`, made by parameter `name`: `Err` names it and gives the rule
    /// the loop refused it by.
    pub async fn apply(&self, name: &str, setting: Setting) -> Result<(), String> {
        let r = match setting {
            Setting::Mission(req) => self.request(|r| Command::Mission(req, r)).await.map(drop),
            Setting::Wind(w) => self.request(|r| Command::SetWind(w, r)).await.map(drop),
            Setting::TimeScale(x) => {
                let pace = Pace::scaled(x).map_err(|r| r.renamed(name).to_string())?;
                self.request(|r| Command::SetPace(pace, r)).await.map(drop)
            }
        };
        r.map_err(|e| e.of_parameter(name))
    }
}

impl RequestError {
    /// What to tell whoever set parameter `name`: the rule it broke, or why the loop did not answer.
    pub fn of_parameter(self, name: &str) -> String {
        match self {
            RequestError::Refused(refusal) => format!("{name}: {refusal}"),
            other => other.to_string(),
        }
    }
}

//! [`builtin`]: the shipped grasp policies by name, as `odip run --grasp-policy NAME`,
//! `odip grasp-eval --policy NAME` and `odip.run(grasp_policy="NAME")` make them.
use std::path::Path;

use odip_env::physics::GripperParameters;

use super::{AntipodalPolicy, C2fModel, C2fPolicy, GraspPolicy, RandomPolicy, TopDownPolicy};
use crate::error::{AgentError, Result};

/// The names [`builtin`] accepts.
pub const BUILTIN: [&str; 5] = ["random", "top-down", "antipodal", "learned", "c2f"];

/// The built-in policy called `name` for a gripper of `gripper`'s size; `model` is the
/// checkpoint of `learned` and `c2f` (`None`: the shipped one, compiled in; `c2f` ranks
/// the network's decoded grasps alone, `learned` antipodal pairs beside them, see
/// [`C2fPolicy::analytic`]), `seed` the stream of
/// `random`. An unknown name is [`AgentError::UnknownPolicy`].
pub fn builtin(name: &str, model: Option<&Path>, gripper: &GripperParameters, seed: u64) -> Result<Box<dyn GraspPolicy>> {
    Ok(match name {
        "random" => Box::new(RandomPolicy::new(seed)),
        "top-down" => Box::new(TopDownPolicy::default()),
        "antipodal" => Box::new(AntipodalPolicy::new(gripper.clone())),
        "learned" | "c2f" => {
            let m = match model {
                Some(path) => C2fModel::load(path).map_err(|e| AgentError::Data(format!("loading the learned grasp policy {}: {e}", path.display())))?,
                None => C2fModel::shipped().map_err(|e| AgentError::Data(format!("loading the shipped learned grasp policy: {e}")))?,
            };
            let mut p = C2fPolicy::new(m, gripper.clone());
            if name == "c2f" {
                p.analytic = None;
            }
            Box::new(p)
        }
        other => return Err(AgentError::UnknownPolicy(other.into())),
    })
}

//! [`Slot`]: one cell with its action mode's helpers (the grasp proposer's
//! candidates), shared by the single and the vector binding.
use odip_agent::{GraspCandidate, GraspPolicy, TopDownPolicy};
use odip_env::cell::ResetInfo;
use odip_env::{Cell, CellConfig, GorAction, Observation, ResetOptions, StepOutcome};

use crate::errors::{catch, BindError};

/// An action as the Python side hands it over, after its shape and dtype were checked.
#[derive(Clone, Debug)]
pub enum Command {
    /// The full GOR action.
    Pose(GorAction),
    /// `x, y, yaw, width`; z from the robot's depth image.
    TopDown { x: f32, y: f32, yaw: f32, width: f32, release: Option<[f32; 2]> },
    /// Index into the proposer's current candidates (taken modulo their number).
    Proposer { index: usize, release: Option<[f32; 2]> },
}

/// What one cell is asked to do.
#[derive(Clone, Debug)]
pub enum Job {
    Reset { seed: u64, options: ResetOptions },
    Step(GorAction),
}

/// What a job returns.
pub enum Output {
    Reset(Box<Observation>, ResetInfo),
    Step(Box<StepOutcome>),
}

/// One cell, its optional grasp proposer, and the proposer's candidates for
/// the current observation.
pub struct Slot {
    cell: Cell,
    policy: Option<TopDownPolicy>,
    candidates: Vec<GraspCandidate>,
    poisoned: bool,
}

impl Slot {
    pub fn new(config: CellConfig, proposer: Option<usize>) -> Result<Slot, BindError> {
        let policy = proposer.map(|n| TopDownPolicy { candidates: n, max_width: config.gripper.max_opening, ..Default::default() });
        let cell = catch(|| Ok(Cell::new(config)?))?;
        Ok(Slot { cell, policy, candidates: Vec::new(), poisoned: false })
    }

    pub fn cell(&self) -> Result<&Cell, BindError> {
        if self.poisoned {
            return Err(BindError::Poisoned);
        }
        Ok(&self.cell)
    }

    pub fn candidates(&self) -> &[GraspCandidate] {
        &self.candidates
    }

    /// Turns `command` into a validated GOR action without changing anything.
    pub fn prepare(&self, command: Command) -> Result<GorAction, BindError> {
        let cell = self.cell()?;
        catch(|| {
            let action = match command {
                Command::Pose(a) => a,
                Command::TopDown { x, y, yaw, width, release } => with_release(cell.top_down_action(x, y, yaw, width)?, release),
                Command::Proposer { index, release } => {
                    let a = match self.candidates.len() {
                        0 => cell.top_down_action(0.0, 0.0, 0.0, cell.config().gripper.max_opening)?,
                        m => self.candidates[index % m].action.clone(),
                    };
                    with_release(a, release)
                }
            };
            action.validate(cell.envelope(), cell.config().gripper.max_opening)?;
            Ok(action)
        })
    }

    /// Runs `job`; on success refreshes the proposer's candidates. After a
    /// panic the slot refuses every further call.
    pub fn run(&mut self, job: Job) -> Result<Output, BindError> {
        if self.poisoned {
            return Err(BindError::Poisoned);
        }
        let r = catch(|| {
            let out = match &job {
                Job::Reset { seed, options } => {
                    let (obs, info) = self.cell.reset(*seed, options)?;
                    Output::Reset(Box::new(obs), info)
                }
                Job::Step(action) => Output::Step(Box::new(self.cell.step(action)?)),
            };
            if let Some(policy) = self.policy.as_mut() {
                let obs = match &out {
                    Output::Reset(o, _) => o,
                    Output::Step(s) => &s.observation,
                };
                // a cloud the proposer cannot use leaves no candidates (the documented fallback applies)
                self.candidates = policy.propose(obs, self.cell.envelope()).unwrap_or_default();
            }
            Ok(out)
        });
        if matches!(r, Err(BindError::Panic(_))) {
            self.poisoned = true;
        }
        r
    }
}

fn with_release(mut a: GorAction, release: Option<[f32; 2]>) -> GorAction {
    a.release = release;
    a
}

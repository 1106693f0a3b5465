//! Environments by Gymnasium ID, with their time limits.

use crate::classic::{Acrobot, CartPole, Classic, MountainCar, MountainCarContinuous, Pendulum};
use crate::env::{Env, EnvError};
use crate::wrappers::TimeLimit;

/// A registered environment.
#[derive(Clone, Copy)]
pub struct EnvSpec {
    /// Gymnasium ID.
    pub id: &'static str,
    /// The `TimeLimit` that [`make`] applies.
    pub max_episode_steps: Option<usize>,
    /// Gymnasium's `reward_threshold` ("solved"), if it has one.
    pub reward_threshold: Option<f64>,
    /// One-line description.
    pub description: &'static str,
    /// Builds the unwrapped environment (MuJoCo tasks can fail: model files missing).
    pub build: fn() -> Result<Box<dyn Env>, EnvError>,
}

impl std::fmt::Debug for EnvSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvSpec")
            .field("id", &self.id)
            .field("max_episode_steps", &self.max_episode_steps)
            .finish()
    }
}

static REGISTRY: &[EnvSpec] = &[
    EnvSpec {
        id: "CartPole-v0",
        max_episode_steps: Some(200),
        reward_threshold: Some(195.0),
        description: "cart-pole balancing, 200-step limit",
        build: || Ok(Box::new(Classic::new(CartPole::discrete()))),
    },
    EnvSpec {
        id: "CartPole-v1",
        max_episode_steps: Some(500),
        reward_threshold: Some(475.0),
        description: "cart-pole balancing, 500-step limit",
        build: || Ok(Box::new(Classic::new(CartPole::discrete()))),
    },
    EnvSpec {
        id: "CartPoleContinuous-v0",
        max_episode_steps: Some(500),
        reward_threshold: Some(475.0),
        description: "CartPole-v1 with force 10·clip(a, −1, 1), a ∈ [−1, 1] (dissertation §3.4.3)",
        build: || Ok(Box::new(Classic::new(CartPole::continuous()))),
    },
    EnvSpec {
        id: "Acrobot-v1",
        max_episode_steps: Some(500),
        reward_threshold: Some(-100.0),
        description: "two-link swing-up",
        build: || Ok(Box::new(Classic::new(Acrobot::default()))),
    },
    EnvSpec {
        id: "MountainCar-v0",
        max_episode_steps: Some(200),
        reward_threshold: Some(-110.0),
        description: "under-powered car, discrete push",
        build: || Ok(Box::new(Classic::new(MountainCar::default()))),
    },
    EnvSpec {
        id: "MountainCarContinuous-v0",
        max_episode_steps: Some(999),
        reward_threshold: Some(90.0),
        description: "under-powered car, continuous force",
        build: || Ok(Box::new(Classic::new(MountainCarContinuous::default()))),
    },
    EnvSpec {
        id: "Pendulum-v1",
        max_episode_steps: Some(200),
        reward_threshold: None,
        description: "inverted pendulum swing-up",
        build: || Ok(Box::new(Classic::new(Pendulum::default()))),
    },
    #[cfg(feature = "box2d")]
    EnvSpec {
        id: "LunarLander-v3",
        max_episode_steps: Some(1000),
        reward_threshold: Some(200.0),
        description: "Box2D lander, discrete engines",
        build: || Ok(Box::new(crate::box2d::LunarLander::new(false))),
    },
    #[cfg(feature = "box2d")]
    EnvSpec {
        id: "LunarLanderContinuous-v3",
        max_episode_steps: Some(1000),
        reward_threshold: Some(200.0),
        description: "Box2D lander, continuous throttle",
        build: || Ok(Box::new(crate::box2d::LunarLander::new(true))),
    },
    #[cfg(feature = "box2d")]
    EnvSpec {
        id: "BipedalWalker-v3",
        max_episode_steps: Some(1600),
        reward_threshold: Some(300.0),
        description: "Box2D biped on gently uneven grass, 4 motor torques",
        build: || Ok(Box::new(crate::box2d::BipedalWalker::new(false))),
    },
    #[cfg(feature = "box2d")]
    EnvSpec {
        id: "BipedalWalkerHardcore-v3",
        max_episode_steps: Some(2000),
        reward_threshold: Some(300.0),
        description: "Box2D biped over stumps, stairs and pits",
        build: || Ok(Box::new(crate::box2d::BipedalWalker::new(true))),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Ant-v4",
        max_episode_steps: Some(1000),
        reward_threshold: Some(6000.0),
        description: "MuJoCo Ant, Gymnasium v4 semantics",
        build: || mujoco_env(crate::mujoco::Task::Ant, crate::mujoco::Version::V4),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Ant-v5",
        max_episode_steps: Some(1000),
        reward_threshold: Some(6000.0),
        description: "MuJoCo Ant, Gymnasium v5 semantics (contact forces observed)",
        build: || mujoco_env(crate::mujoco::Task::Ant, crate::mujoco::Version::V5),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Humanoid-v4",
        max_episode_steps: Some(1000),
        reward_threshold: None,
        description: "MuJoCo Humanoid, Gymnasium v4 semantics",
        build: || mujoco_env(crate::mujoco::Task::Humanoid, crate::mujoco::Version::V4),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Humanoid-v5",
        max_episode_steps: Some(1000),
        reward_threshold: None,
        description: "MuJoCo Humanoid, Gymnasium v5 semantics",
        build: || mujoco_env(crate::mujoco::Task::Humanoid, crate::mujoco::Version::V5),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Reacher-v4",
        max_episode_steps: Some(50),
        reward_threshold: Some(-3.75),
        description: "MuJoCo Reacher, Gymnasium v4 semantics",
        build: || mujoco_env(crate::mujoco::Task::Reacher, crate::mujoco::Version::V4),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Reacher-v5",
        max_episode_steps: Some(50),
        reward_threshold: Some(-3.75),
        description: "MuJoCo Reacher, Gymnasium v5 semantics",
        build: || mujoco_env(crate::mujoco::Task::Reacher, crate::mujoco::Version::V5),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "HalfCheetah-v4",
        max_episode_steps: Some(1000),
        reward_threshold: Some(4800.0),
        description: "MuJoCo HalfCheetah, Gymnasium v4 semantics",
        build: || mujoco_env(crate::mujoco::Task::HalfCheetah, crate::mujoco::Version::V4),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "HalfCheetah-v5",
        max_episode_steps: Some(1000),
        reward_threshold: Some(4800.0),
        description: "MuJoCo HalfCheetah, Gymnasium v5 semantics",
        build: || mujoco_env(crate::mujoco::Task::HalfCheetah, crate::mujoco::Version::V5),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Hopper-v4",
        max_episode_steps: Some(1000),
        reward_threshold: Some(3800.0),
        description: "MuJoCo Hopper, Gymnasium v4 semantics",
        build: || mujoco_env(crate::mujoco::Task::Hopper, crate::mujoco::Version::V4),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Hopper-v5",
        max_episode_steps: Some(1000),
        reward_threshold: Some(3800.0),
        description: "MuJoCo Hopper, Gymnasium v5 semantics",
        build: || mujoco_env(crate::mujoco::Task::Hopper, crate::mujoco::Version::V5),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Walker2d-v4",
        max_episode_steps: Some(1000),
        reward_threshold: None,
        description: "MuJoCo Walker2d, Gymnasium v4 semantics",
        build: || mujoco_env(crate::mujoco::Task::Walker2d, crate::mujoco::Version::V4),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Walker2d-v5",
        max_episode_steps: Some(1000),
        reward_threshold: None,
        description: "MuJoCo Walker2d, Gymnasium v5 semantics",
        build: || mujoco_env(crate::mujoco::Task::Walker2d, crate::mujoco::Version::V5),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Swimmer-v4",
        max_episode_steps: Some(1000),
        reward_threshold: Some(360.0),
        description: "MuJoCo Swimmer, Gymnasium v4 semantics",
        build: || mujoco_env(crate::mujoco::Task::Swimmer, crate::mujoco::Version::V4),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Swimmer-v5",
        max_episode_steps: Some(1000),
        reward_threshold: Some(360.0),
        description: "MuJoCo Swimmer, Gymnasium v5 semantics",
        build: || mujoco_env(crate::mujoco::Task::Swimmer, crate::mujoco::Version::V5),
    },
];

/// A MuJoCo task; the model file comes from the installed Gymnasium, so loading can
/// fail on a machine without it (with a message that says how to install it).
#[cfg(feature = "mujoco")]
fn mujoco_env(
    task: crate::mujoco::Task,
    version: crate::mujoco::Version,
) -> Result<Box<dyn Env>, EnvError> {
    Ok(Box::new(crate::mujoco::Locomotion::new(task, version)?))
}

/// Every registered environment.
pub fn registry() -> &'static [EnvSpec] {
    REGISTRY
}

/// Levenshtein distance, case-insensitive.
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.to_lowercase().chars().collect();
    let b: Vec<char> = b.to_lowercase().chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// Gymnasium's MuJoCo tasks (registered when the `mujoco` feature is on).
const MUJOCO_IDS: &[&str] = &[
    "HalfCheetah",
    "Hopper",
    "Walker2d",
    "Swimmer",
    "Ant",
    "Humanoid",
    "Reacher",
];

/// The spec of `id`, or an error naming the close matches.
pub fn spec(id: &str) -> Result<&'static EnvSpec, EnvError> {
    let stem = id.split('-').next().unwrap_or("");
    if cfg!(not(feature = "mujoco")) && MUJOCO_IDS.contains(&stem) {
        return Err(EnvError::Unavailable(format!(
            "{id} is a MuJoCo task and this build has no MuJoCo: run ./setup.sh (it installs \
             mujoco==3.17.0 into .venv) and build with `--features mujoco`, e.g. \
             `cargo build --release -p probrl-cli --features mujoco`"
        )));
    }
    REGISTRY.iter().find(|s| s.id == id).ok_or_else(|| {
        let lower = id.to_lowercase();
        let stem = lower.split('-').next().unwrap_or("").to_string();
        let mut close: Vec<(usize, &str)> = REGISTRY
            .iter()
            .map(|s| (edit_distance(id, s.id), s.id))
            .filter(|&(d, s)| d <= 3 || (!stem.is_empty() && s.to_lowercase().starts_with(&stem)))
            .collect();
        close.sort();
        EnvError::UnknownId {
            id: id.to_string(),
            close: close.into_iter().map(|(_, s)| s.to_string()).collect(),
        }
    })
}

/// The environment `id` with its time limit, as `gymnasium.make(id)`. IDs of the form
/// `gym:ID` run Gymnasium's own environment through the `gymnasium` feature's bridge.
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    if let Some(gym_id) = id.strip_prefix("gym:") {
        return make_gymnasium(gym_id);
    }
    let spec = spec(id)?;
    let env = (spec.build)()?;
    Ok(match spec.max_episode_steps {
        Some(limit) => Box::new(TimeLimit::new(env, limit)),
        None => env,
    })
}

/// The environment `id` without its time limit (`env.unwrapped`). A `gym:ID` keeps
/// Gymnasium's wrappers.
pub fn make_unwrapped(id: &str) -> Result<Box<dyn Env>, EnvError> {
    if let Some(gym_id) = id.strip_prefix("gym:") {
        return make_gymnasium(gym_id);
    }
    (spec(id)?.build)()
}

#[cfg(feature = "gymnasium")]
fn make_gymnasium(id: &str) -> Result<Box<dyn Env>, EnvError> {
    Ok(Box::new(crate::gym_bridge::GymEnv::new(id)?))
}

#[cfg(not(feature = "gymnasium"))]
fn make_gymnasium(id: &str) -> Result<Box<dyn Env>, EnvError> {
    Err(EnvError::Bridge(format!(
        "`gym:{id}` needs the Gymnasium bridge: rebuild with `--features gymnasium` (and run ./setup.sh for .venv)"
    )))
}

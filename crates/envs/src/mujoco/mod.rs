//! MuJoCo locomotion tasks (Gymnasium's `mujoco` family, v4 and v5) on MuJoCo 3.17.0
//! through `mujoco-rs`: HalfCheetah, Hopper, Walker2d, Ant, Humanoid, Reacher, Swimmer.
//!
//! Models are read from the installed Gymnasium package's `envs/mujoco/assets`
//! (`PROBRL_MUJOCO_ASSETS`, else the project's `.venv`), never copied. A step is
//! Gymnasium's `do_simulation`: ctrl = action, `frame_skip` calls of `mj_step`, then
//! `mj_rnePostConstraint`. Snapshots copy the whole `mjData` (`mj_copyData`), so
//! restoring is exact and costs one copy. The torque cost is computed in `float32`
//! as NumPy 2 does for a `float32` action.
//!
//! Reset noise comes from NumPy's PCG64 exactly as Gymnasium draws it, uniform and
//! (HalfCheetah's and Ant's velocities) normal by NumPy's own ziggurat, so a seeded
//! reset gives Gymnasium's state bit for bit.

use std::path::PathBuf;
use std::sync::Arc;

use mujoco_rs::prelude::*;
use probrl_rng::NumpyRng;

use crate::env::{Env, EnvError, Info, Snapshot, Transition, check_state, reseed};
use crate::space::{Action, Dtype, Space};

/// Gymnasium's version of a task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Version {
    /// v4.
    V4,
    /// v5.
    V5,
}

/// The implemented tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    /// HalfCheetah: run forward; never terminates.
    HalfCheetah,
    /// Hopper: hop forward while healthy.
    Hopper,
    /// Walker2d: walk forward while healthy.
    Walker2d,
    /// Swimmer: swim forward; never terminates.
    Swimmer,
    /// Reacher: bring the fingertip to a random target; never terminates.
    Reacher,
    /// Ant: a quadruped walking forward while healthy (v5 observes contact forces).
    Ant,
    /// Humanoid: a biped walking forward while its torso stays between 1 and 2 m.
    Humanoid,
}

/// Gymnasium's `is_healthy`: open intervals for the torso height qpos[1], its angle
/// qpos[2] and (Hopper) every state entry from the third on.
#[derive(Clone, Copy)]
struct Healthy {
    z: (f64, f64),
    angle: (f64, f64),
    state: Option<(f64, f64)>,
}

/// A task's constants (Gymnasium's constructor defaults).
struct Params {
    xml: &'static str,
    frame_skip: usize,
    ctrl_cost_weight: f32,
    reset_noise_scale: f64,
    /// Leading qpos entries left out of the observation.
    skipped_qpos: usize,
    /// Velocities in the observation are clipped to ±10.
    clip_velocity: bool,
    /// The healthy check, if the task has one.
    healthy: Option<Healthy>,
    /// Normal (not uniform) velocity noise at reset.
    normal_velocity_noise: bool,
}

fn params(task: Task, version: Version) -> Params {
    match task {
        Task::HalfCheetah => Params {
            xml: "half_cheetah.xml",
            frame_skip: 5,
            ctrl_cost_weight: 0.1,
            reset_noise_scale: 0.1,
            skipped_qpos: 1,
            clip_velocity: false,
            healthy: None,
            normal_velocity_noise: true,
        },
        Task::Hopper => Params {
            xml: "hopper.xml",
            frame_skip: 4,
            ctrl_cost_weight: 1e-3,
            reset_noise_scale: 5e-3,
            skipped_qpos: 1,
            clip_velocity: true,
            healthy: Some(Healthy {
                z: (0.7, f64::INFINITY),
                angle: (-0.2, 0.2),
                state: Some((-100.0, 100.0)),
            }),
            normal_velocity_noise: false,
        },
        Task::Walker2d => Params {
            xml: match version {
                Version::V4 => "walker2d.xml",
                Version::V5 => "walker2d_v5.xml",
            },
            frame_skip: 4,
            ctrl_cost_weight: 1e-3,
            reset_noise_scale: 5e-3,
            skipped_qpos: 1,
            clip_velocity: true,
            healthy: Some(Healthy {
                z: (0.8, 2.0),
                angle: (-1.0, 1.0),
                state: None,
            }),
            normal_velocity_noise: false,
        },
        Task::Ant => Params {
            xml: "ant.xml",
            frame_skip: 5,
            ctrl_cost_weight: 0.5,
            reset_noise_scale: 0.1,
            skipped_qpos: 2,
            clip_velocity: false,
            healthy: None,
            normal_velocity_noise: true,
        },
        Task::Humanoid => Params {
            xml: "humanoid.xml",
            frame_skip: 5,
            ctrl_cost_weight: 0.1,
            reset_noise_scale: 1e-2,
            skipped_qpos: 2,
            clip_velocity: false,
            healthy: None,
            normal_velocity_noise: false,
        },
        Task::Reacher => Params {
            xml: "reacher.xml",
            frame_skip: 2,
            ctrl_cost_weight: 1.0,
            reset_noise_scale: 0.1,
            skipped_qpos: 0,
            clip_velocity: false,
            healthy: None,
            normal_velocity_noise: false,
        },
        Task::Swimmer => Params {
            xml: "swimmer.xml",
            frame_skip: 4,
            ctrl_cost_weight: 1e-4,
            reset_noise_scale: 0.1,
            skipped_qpos: 2,
            clip_velocity: false,
            healthy: None,
            normal_velocity_noise: false,
        },
    }
}

/// The directory holding Gymnasium's MuJoCo model files.
pub fn assets_dir() -> Result<PathBuf, EnvError> {
    if let Some(dir) = std::env::var_os("PROBRL_MUJOCO_ASSETS") {
        return Ok(PathBuf::from(dir));
    }
    let lib = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/lib");
    let found = std::fs::read_dir(&lib).ok().and_then(|entries| {
        entries
            .filter_map(Result::ok)
            .map(|e| e.path().join("site-packages/gymnasium/envs/mujoco/assets"))
            .find(|p| p.is_dir())
    });
    found.ok_or_else(|| {
        EnvError::Bridge(format!(
            "Gymnasium's MuJoCo assets not found under {}: run ./setup.sh, or set \
             PROBRL_MUJOCO_ASSETS to gymnasium/envs/mujoco/assets",
            lib.display()
        ))
    })
}

/// A MuJoCo locomotion task.
pub struct Locomotion {
    task: Task,
    version: Version,
    params: Params,
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    /// Reacher's fingertip and target bodies.
    reacher_bodies: Option<(usize, usize)>,
    /// Ant's torso body.
    torso: Option<usize>,
    rng: NumpyRng,
    seeded: bool,
    ready: bool,
    obs: Vec<f64>,
    info: Info,
    observation_space: Space,
    action_space: Space,
    /// This environment's key in [`RENDERERS`].
    renderer_key: u64,
    /// The model camera frames are drawn from ([`Env::set_camera`]); Gymnasium's
    /// default free camera when `None`.
    camera_id: Option<i32>,
}

/// Gymnasium's frame size for the MuJoCo tasks (`DEFAULT_SIZE`).
const FRAME_SIZE: u32 = 480;

thread_local! {
    /// The offscreen renderers of the environments rendering on this thread, by key. An
    /// OpenGL context is current on one thread only, so an environment that moves
    /// between threads (it is `Send`) gets a new renderer on the new one.
    static RENDERERS: std::cell::RefCell<std::collections::HashMap<u64, mujoco_rs::renderer::MjRenderer>> =
        std::cell::RefCell::new(std::collections::HashMap::new());
}

/// Gymnasium's camera for `task`: `OffScreenViewer._init_camera` (a free camera looking
/// at the median geom position from the model's extent, at the first frame), then the
/// task's `DEFAULT_CAMERA_CONFIG`.
fn camera(task: Task, version: Version, model: &MjModel, data: &MjData<Arc<MjModel>>) -> MjvCamera {
    let mut cam = MjvCamera {
        type_: MjtCamera::mjCAMERA_FREE as i32,
        fixedcamid: -1,
        ..MjvCamera::default()
    };
    let positions = data.geom_xpos();
    for axis in 0..3 {
        let mut v: Vec<f64> = positions.iter().map(|p| p[axis]).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        // NumPy's median: the mean of the two middle values for an even count.
        cam.lookat[axis] = if n == 0 {
            0.0
        } else if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        };
    }
    cam.distance = model.stat().extent;
    let track = |cam: &mut MjvCamera, body: i32, distance: f64, z: f64| {
        cam.trackbodyid = body;
        cam.distance = distance;
        cam.lookat = [0.0, 0.0, z];
        cam.elevation = -20.0;
    };
    match (task, version) {
        (Task::HalfCheetah | Task::Ant, _) => cam.distance = 4.0,
        (Task::Hopper, _) => track(&mut cam, 2, 3.0, 1.15),
        (Task::Walker2d, _) => track(&mut cam, 2, 4.0, 1.15),
        (Task::Humanoid, _) => track(&mut cam, 1, 4.0, 2.0),
        (Task::Reacher, Version::V4) => cam.trackbodyid = 0,
        (Task::Reacher, Version::V5) | (Task::Swimmer, _) => {}
    }
    cam
}

/// Routes MuJoCo's messages through [`mujoco_message`] before the first model loads —
/// MuJoCo's own handler prints every warning each time and appends it to
/// `MUJOCO_LOG.TXT` in the working directory.
fn install_message_handler() {
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        // SAFETY: every model load runs this first, and `call_once` holds other callers
        // until it returns, so no thread uses MuJoCo while the handler is installed.
        #[allow(unsafe_code)]
        unsafe {
            mujoco_rs::logging::set_log_handler(mujoco_message)
        };
    });
}

/// MuJoCo's message handler: each distinct warning once on stderr (none under
/// [`crate::set_quiet`]), errors always (MuJoCo then ends the process), info and debug
/// messages dropped.
fn mujoco_message(message: &MjLogMessage) {
    use std::io::Write as _;
    static SEEN: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let text = message.subject().trim().to_string();
    match message.level() {
        // A failed write to stderr must not panic here (across MuJoCo's FFI frame).
        MjtLogLevel::mjLOG_ERROR => {
            let _ = writeln!(std::io::stderr(), "error: MuJoCo: {text}");
        }
        MjtLogLevel::mjLOG_WARNING if !crate::quiet() => {
            let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
            if !seen.contains(&text) {
                let _ = writeln!(std::io::stderr(), "warning: MuJoCo: {text}");
                seen.push(text);
            }
        }
        _ => {}
    }
}

/// The function that makes MuJoCo's library available, where a build loads it at run
/// time instead of linking it (see [`set_library_loader`]).
static LIBRARY_LOADER: std::sync::OnceLock<fn() -> Result<(), String>> = std::sync::OnceLock::new();

/// Installs `loader`, run before every model load: it makes MuJoCo 3.17.0's library
/// available or says why it cannot (the message becomes [`EnvError::MissingLibrary`]).
/// The Python package's native module loads `libmujoco.so.3.17.0` this way on the first
/// MuJoCo task, so that importing it needs no MuJoCo. The first loader installed stays.
pub fn set_library_loader(loader: fn() -> Result<(), String>) {
    let _ = LIBRARY_LOADER.set(loader);
}

impl Locomotion {
    /// The task in Gymnasium's `version`, its model loaded from [`assets_dir`].
    pub fn new(task: Task, version: Version) -> Result<Self, EnvError> {
        if let Some(load) = LIBRARY_LOADER.get() {
            load().map_err(EnvError::MissingLibrary)?;
        }
        install_message_handler();
        let params = params(task, version);
        let path = assets_dir()?.join(params.xml);
        let model = Arc::new(
            MjModel::from_xml(&path)
                .map_err(|e| EnvError::Bridge(format!("loading {}: {e:?}", path.display())))?,
        );
        let data = MjData::new(model.clone());
        let (nq, nv, nu) = (
            model.ffi().nq as usize,
            model.ffi().nv as usize,
            model.ffi().nu as usize,
        );
        let ctrl_range = model.actuator_ctrlrange();
        let low: Vec<f64> = (0..nu).map(|i| ctrl_range[i][0] as f32 as f64).collect();
        let high: Vec<f64> = (0..nu).map(|i| ctrl_range[i][1] as f32 as f64).collect();
        let obs_dim = match (task, version) {
            // v4 keeps the third (always 0) coordinate of fingertip − target.
            (Task::Reacher, Version::V4) => 11,
            (Task::Reacher, Version::V5) => 10,
            // v5 adds the clipped external forces on every body but the world.
            (Task::Ant, Version::V5) => nq + nv - 2 + (model.ffi().nbody as usize - 1) * 6,
            // cinert (10), cvel (6) and cfrc_ext (6) per body, qfrc_actuator; v5 drops the
            // world body and the free joint's six actuator forces.
            (Task::Humanoid, Version::V4) => nq + nv - 2 + model.ffi().nbody as usize * 22 + nv,
            (Task::Humanoid, Version::V5) => {
                nq + nv - 2 + (model.ffi().nbody as usize - 1) * 22 + nv - 6
            }
            (_, _) => nq + nv - params.skipped_qpos,
        };
        let torso = if task == Task::Ant {
            model.name_to_id(MjtObjBase::mjOBJ_BODY, "torso")
        } else {
            None
        };
        let reacher_bodies = if task == Task::Reacher {
            let body = |name: &str| {
                model
                    .name_to_id(MjtObjBase::mjOBJ_BODY, name)
                    .ok_or_else(|| {
                        EnvError::Bridge(format!("{}: no body `{name}`", path.display()))
                    })
            };
            Some((body("fingertip")?, body("target")?))
        } else {
            None
        };
        Ok(Self {
            reacher_bodies,
            torso,
            task,
            version,
            init_qpos: data.qpos().to_vec(),
            init_qvel: data.qvel().to_vec(),
            params,
            model,
            data,
            rng: NumpyRng::new(0),
            seeded: false,
            ready: false,
            obs: vec![0.0; obs_dim],
            info: Info::default(),
            observation_space: Space::Box {
                low: vec![f64::NEG_INFINITY; obs_dim],
                high: vec![f64::INFINITY; obs_dim],
                dtype: Dtype::F64,
            },
            action_space: Space::Box {
                low,
                high,
                dtype: Dtype::F32,
            },
            camera_id: None,
            renderer_key: {
                static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
                NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            },
        })
    }

    fn dt(&self) -> f64 {
        self.model.opt().timestep * self.params.frame_skip as f64
    }

    /// Reacher: fingertip − target (body frame positions).
    fn fingertip_to_target(&self) -> [f64; 3] {
        let (f, t) = self.reacher_bodies.expect("Reacher's bodies");
        let x = self.data.xpos();
        [x[f][0] - x[t][0], x[f][1] - x[t][1], x[f][2] - x[t][2]]
    }

    fn observe(&mut self) {
        if self.task == Task::Reacher {
            let qpos = self.data.qpos();
            let qvel = self.data.qvel();
            let d = self.fingertip_to_target();
            let obs = [
                qpos[0].cos(),
                qpos[1].cos(),
                qpos[0].sin(),
                qpos[1].sin(),
                qpos[2],
                qpos[3],
                qvel[0],
                qvel[1],
                d[0],
                d[1],
                d[2],
            ];
            let n = self.obs.len();
            self.obs.copy_from_slice(&obs[..n]);
            return;
        }
        let skip = self.params.skipped_qpos;
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let n = qpos.len() - skip;
        self.obs[..n].copy_from_slice(&qpos[skip..]);
        for (o, &v) in self.obs[n..].iter_mut().zip(qvel) {
            *o = if self.params.clip_velocity {
                v.clamp(-10.0, 10.0)
            } else {
                v
            };
        }
        if self.task == Task::Humanoid {
            let (body0, actuator0) = match self.version {
                Version::V4 => (0, 0),
                Version::V5 => (1, 6),
            };
            let extras: Vec<f64> = self.data.cinert()[body0..]
                .iter()
                .flatten()
                .chain(self.data.cvel()[body0..].iter().flatten())
                .chain(&self.data.qfrc_actuator()[actuator0..])
                .chain(self.data.cfrc_ext()[body0..].iter().flatten())
                .copied()
                .collect();
            let start = n + qvel.len();
            self.obs[start..].copy_from_slice(&extras);
        }
        if self.task == Task::Ant && self.version == Version::V5 {
            let start = n + qvel.len();
            let forces = self.data.cfrc_ext();
            for (o, f) in self.obs[start..]
                .iter_mut()
                .zip(forces[1..].iter().flatten())
            {
                *o = f.clamp(-1.0, 1.0);
            }
        }
    }

    /// Gymnasium's `_get_reset_info`: nothing for v4 (and Reacher), the position keys of
    /// the v5 tasks (and Humanoid-v5's tendon arrays).
    fn set_reset_info(&mut self) {
        self.info.clear();
        if self.version == Version::V4 {
            return;
        }
        let qpos = self.data.qpos();
        let x = ("x_position", qpos[0]);
        self.info.entries = match self.task {
            Task::HalfCheetah => vec![x],
            Task::Hopper | Task::Walker2d => {
                vec![x, ("z_distance_from_origin", qpos[1] - self.init_qpos[1])]
            }
            Task::Ant | Task::Swimmer | Task::Humanoid => vec![
                x,
                ("y_position", qpos[1]),
                ("distance_from_origin", numpy_norm(&qpos[..2])),
            ],
            Task::Reacher => vec![],
        };
        if self.task == Task::Humanoid {
            self.set_tendon_info();
        }
    }

    /// Humanoid-v5's `tendon_length` and `tendon_velocity` info arrays.
    fn set_tendon_info(&mut self) {
        self.info.arrays = vec![
            ("tendon_length", self.data.ten_length().to_vec()),
            ("tendon_velocity", self.data.ten_velocity().to_vec()),
        ];
    }

    /// Gymnasium's `set_state`: qpos, qvel, then `mj_forward`.
    fn write_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// Ant's reward, termination and info after the step (Gymnasium's ant_v4/ant_v5).
    fn ant_transition(
        &mut self,
        torso: usize,
        before: Option<[f64; 2]>,
        ctrl_cost: f64,
    ) -> Result<Transition<'_>, EnvError> {
        let before = before.expect("Ant has a torso");
        let after = [self.data.xpos()[torso][0], self.data.xpos()[torso][1]];
        let dt = self.dt();
        let (x_velocity, y_velocity) = ((after[0] - before[0]) / dt, (after[1] - before[1]) / dt);
        let state: Vec<f64> = self
            .data
            .qpos()
            .iter()
            .chain(self.data.qvel())
            .copied()
            .collect();
        let healthy = state.iter().all(|v| v.is_finite()) && (0.2..=1.0).contains(&state[2]);
        let forward = x_velocity;
        let (qx, qy) = (self.data.qpos()[0], self.data.qpos()[1]);
        match self.version {
            Version::V4 => {
                let survive = 1.0;
                let reward = (forward + survive) - ctrl_cost;
                self.info.entries = vec![
                    ("reward_forward", forward),
                    ("reward_ctrl", -ctrl_cost),
                    ("reward_survive", survive),
                    ("x_position", after[0]),
                    ("y_position", after[1]),
                    ("distance_from_origin", numpy_norm(&after)),
                    ("x_velocity", x_velocity),
                    ("y_velocity", y_velocity),
                    ("forward_reward", forward),
                ];
                Transition::checked(&self.obs, reward, !healthy, &self.info)
            }
            Version::V5 => {
                let survive = f64::from(healthy);
                let squares: Vec<f64> = self
                    .data
                    .cfrc_ext()
                    .iter()
                    .flatten()
                    .map(|f| f.clamp(-1.0, 1.0).powi(2))
                    .collect();
                let contact_cost = 5e-4 * numpy_sum(&squares);
                let reward = (forward + survive) - (ctrl_cost + contact_cost);
                self.info.entries = vec![
                    ("x_position", qx),
                    ("y_position", qy),
                    ("distance_from_origin", numpy_norm(&[qx, qy])),
                    ("x_velocity", x_velocity),
                    ("y_velocity", y_velocity),
                    ("reward_forward", forward),
                    ("reward_ctrl", -ctrl_cost),
                    ("reward_contact", -contact_cost),
                    ("reward_survive", survive),
                ];
                Transition::checked(&self.obs, reward, !healthy, &self.info)
            }
        }
    }

    /// The mass-weighted mean of the bodies' centres of mass, x and y.
    fn mass_center(&self) -> [f64; 2] {
        let mass = self.model.body_mass();
        let xipos = self.data.xipos();
        let mut num = [0.0f64; 2];
        for (m, p) in mass.iter().zip(xipos) {
            num[0] += m * p[0];
            num[1] += m * p[1];
        }
        let total = numpy_sum(mass);
        [num[0] / total, num[1] / total]
    }

    /// Humanoid's reward, termination and info (Gymnasium's humanoid_v4/v5); the
    /// control cost is on `data.ctrl` in float64, as Gymnasium computes it.
    fn humanoid_transition(&mut self, before: [f64; 2]) -> Result<Transition<'_>, EnvError> {
        let after = self.mass_center();
        let dt = self.dt();
        let (x_velocity, y_velocity) = ((after[0] - before[0]) / dt, (after[1] - before[1]) / dt);
        let squares: Vec<f64> = self.data.ctrl().iter().map(|c| c * c).collect();
        let ctrl_cost = 0.1 * numpy_sum(&squares);
        let forward = 1.25 * x_velocity;
        let z = self.data.qpos()[2];
        let healthy = 1.0 < z && z < 2.0;
        let (qx, qy) = (self.data.qpos()[0], self.data.qpos()[1]);
        match self.version {
            Version::V4 => {
                let survive = 5.0;
                let reward = (forward + survive) - ctrl_cost;
                self.info.entries = vec![
                    ("reward_linvel", forward),
                    ("reward_quadctrl", -ctrl_cost),
                    ("reward_alive", survive),
                    ("x_position", after[0]),
                    ("y_position", after[1]),
                    ("distance_from_origin", numpy_norm(&after)),
                    ("x_velocity", x_velocity),
                    ("y_velocity", y_velocity),
                    ("forward_reward", forward),
                ];
                Transition::checked(&self.obs, reward, !healthy, &self.info)
            }
            Version::V5 => {
                let survive = 5.0 * f64::from(healthy);
                let forces: Vec<f64> = self
                    .data
                    .cfrc_ext()
                    .iter()
                    .flatten()
                    .map(|f| f * f)
                    .collect();
                let contact_cost = (5e-7 * numpy_sum(&forces)).min(10.0);
                let reward = (forward + survive) - (ctrl_cost + contact_cost);
                self.info.entries = vec![
                    ("x_position", qx),
                    ("y_position", qy),
                    ("distance_from_origin", numpy_norm(&[qx, qy])),
                    ("x_velocity", x_velocity),
                    ("y_velocity", y_velocity),
                    ("reward_survive", survive),
                    ("reward_forward", forward),
                    ("reward_ctrl", -ctrl_cost),
                    ("reward_contact", -contact_cost),
                ];
                self.set_tendon_info();
                Transition::checked(&self.obs, reward, !healthy, &self.info)
            }
        }
    }

    fn is_healthy(&self) -> bool {
        let Some(Healthy {
            z: (z_lo, z_hi),
            angle: (a_lo, a_hi),
            state: state_range,
        }) = self.params.healthy
        else {
            return true;
        };
        let qpos = self.data.qpos();
        let (z, angle) = (qpos[1], qpos[2]);
        let state_ok = state_range.is_none_or(|(lo, hi)| {
            qpos.iter()
                .chain(self.data.qvel())
                .skip(2)
                .all(|&s| lo < s && s < hi)
        });
        state_ok && z_lo < z && z < z_hi && a_lo < angle && angle < a_hi
    }
}

/// `np.linalg.norm` of a short float64 vector, in one fixed order on every host: √ of a
/// chain of fused multiply-adds. NumPy takes √(x·x) with OpenBLAS's `ddot`, whose order
/// follows the kernel OpenBLAS picks for the CPU: the FMA chain on the host where this
/// was matched (NumPy 2.4.6, lengths 2 to 9), a plain sum of squares with the Haswell
/// kernel it picks on AVX2-only CPUs (an AMD EPYC) — there the two differ in the last
/// bit for ~8% of 2-vectors, and `python/tests/test_envs.py` allows that rounding.
fn numpy_norm(values: &[f64]) -> f64 {
    values.iter().fold(0.0, |acc, &v| v.mul_add(v, acc)).sqrt()
}

/// NumPy's pairwise `np.sum` (float32 accumulates in float32, float64 in float64):
/// fewer than 8 values in order; up to 128 with 8 accumulators combined pairwise;
/// beyond that, the two halves (split at a multiple of 8) recursively.
fn numpy_sum<T>(v: &[T]) -> T
where
    T: Copy + Default + std::ops::Add<Output = T> + std::ops::AddAssign,
{
    if v.len() < 8 {
        let mut s = T::default();
        for &x in v {
            s += x;
        }
        s
    } else if v.len() <= 128 {
        let mut r = [T::default(); 8];
        r.copy_from_slice(&v[..8]);
        let mut i = 8;
        while i + 8 <= v.len() {
            for (k, rk) in r.iter_mut().enumerate() {
                *rk += v[i + k];
            }
            i += 8;
        }
        let mut s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &v[i..] {
            s += x;
        }
        s
    } else {
        let half = (v.len() / 2) / 8 * 8;
        numpy_sum(&v[..half]) + numpy_sum(&v[half..])
    }
}

impl Env for Locomotion {
    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        reseed(&mut self.rng, &mut self.seeded, seed);
        self.data.reset();
        let noise = self.params.reset_noise_scale;
        let mut qpos: Vec<f64> = self
            .init_qpos
            .iter()
            .map(|q| self.rng.uniform(-noise, noise) + q)
            .collect();
        if self.task == Task::Reacher {
            // The goal: uniform in the square until inside the disc of radius 0.2.
            let goal = loop {
                let g = [self.rng.uniform(-0.2, 0.2), self.rng.uniform(-0.2, 0.2)];
                if numpy_norm(&g) < 0.2 {
                    break g;
                }
            };
            let n = qpos.len();
            qpos[n - 2..].copy_from_slice(&goal);
            let mut qvel: Vec<f64> = self
                .init_qvel
                .iter()
                .map(|v| v + self.rng.uniform(-0.005, 0.005))
                .collect();
            let n = qvel.len();
            qvel[n - 2..].fill(0.0);
            self.write_state(&qpos, &qvel);
            self.observe();
            self.ready = true;
            self.set_reset_info();
            return Ok((&self.obs, &self.info));
        }
        let qvel: Vec<f64> = if self.params.normal_velocity_noise {
            self.init_qvel
                .iter()
                .map(|v| v + noise * self.rng.standard_normal())
                .collect()
        } else {
            self.init_qvel
                .iter()
                .map(|v| v + self.rng.uniform(-noise, noise))
                .collect()
        };
        self.write_state(&qpos, &qvel);
        self.observe();
        self.ready = true;
        self.set_reset_info();
        Ok((&self.obs, &self.info))
    }

    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        if !self.ready {
            return Err(EnvError::NotReset);
        }
        self.action_space.check_action(&action)?;
        let Action::Continuous(values) = action else {
            unreachable!("checked against the action space")
        };
        let action32: Vec<f32> = values.iter().map(|&a| a as f32).collect();
        let xy_before = [self.data.qpos()[0], self.data.qpos()[1]];
        // Reacher-v4 scores the distance before the step, v5 after it.
        let ant_before = self
            .torso
            .map(|b| [self.data.xpos()[b][0], self.data.xpos()[b][1]]);
        let humanoid_before = (self.task == Task::Humanoid).then(|| self.mass_center());
        let reacher_before = (self.task == Task::Reacher && self.version == Version::V4)
            .then(|| self.fingertip_to_target());
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(&action32) {
            *c = a as f64;
        }
        for _ in 0..self.params.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
        let (x_after, y_after) = (self.data.qpos()[0], self.data.qpos()[1]);
        let dt = self.dt();
        let x_velocity = (x_after - xy_before[0]) / dt;
        self.observe();
        let squares: Vec<f32> = action32.iter().map(|a| a * a).collect();
        if self.task == Task::Reacher {
            let d = reacher_before.unwrap_or_else(|| self.fingertip_to_target());
            let reward_dist = -numpy_norm(&d);
            // −np.square(a).sum() · 1 stays float32.
            let reward_ctrl = (-numpy_sum(&squares)) as f64;
            self.info.entries = vec![("reward_dist", reward_dist), ("reward_ctrl", reward_ctrl)];
            return Transition::checked(&self.obs, reward_dist + reward_ctrl, false, &self.info);
        }
        let ctrl_cost = (self.params.ctrl_cost_weight * numpy_sum(&squares)) as f64;
        if let (Task::Ant, Some(torso)) = (self.task, self.torso) {
            return self.ant_transition(torso, ant_before, ctrl_cost);
        }
        if let Some(before) = humanoid_before {
            return self.humanoid_transition(before);
        }
        let forward = x_velocity;
        let healthy = self.is_healthy();
        let (reward, terminated, survive) = match self.params.healthy {
            None => (forward - ctrl_cost, false, None),
            Some(_) => {
                let survive = match self.version {
                    // v4 pays the healthy reward on every step when unhealthy ends the
                    // episode (terminate_when_unhealthy is on by default).
                    Version::V4 => 1.0,
                    Version::V5 => f64::from(healthy),
                };
                ((forward + survive) - ctrl_cost, !healthy, Some(survive))
            }
        };
        let mut info = vec![("x_position", x_after)];
        match (self.task, self.version) {
            (Task::Swimmer, _) => {
                let y_velocity = (y_after - xy_before[1]) / dt;
                info.extend([
                    ("y_position", y_after),
                    ("distance_from_origin", numpy_norm(&[x_after, y_after])),
                    ("x_velocity", x_velocity),
                    ("y_velocity", y_velocity),
                ]);
                if self.version == Version::V4 {
                    info.extend([
                        ("reward_fwd", forward),
                        ("reward_ctrl", -ctrl_cost),
                        ("forward_reward", forward),
                    ]);
                } else {
                    info.extend([("reward_forward", forward), ("reward_ctrl", -ctrl_cost)]);
                }
            }
            (Task::HalfCheetah, v) => {
                let fwd = if v == Version::V4 {
                    "reward_run"
                } else {
                    "reward_forward"
                };
                info.extend([
                    ("x_velocity", x_velocity),
                    (fwd, forward),
                    ("reward_ctrl", -ctrl_cost),
                ]);
            }
            (_, Version::V4) => info.push(("x_velocity", x_velocity)),
            (_, Version::V5) => {
                info.extend([
                    (
                        "z_distance_from_origin",
                        self.data.qpos()[1] - self.init_qpos[1],
                    ),
                    ("x_velocity", x_velocity),
                    ("reward_forward", forward),
                    ("reward_ctrl", -ctrl_cost),
                    ("reward_survive", survive.unwrap_or(0.0)),
                ]);
            }
        }
        self.info.entries = info;
        Transition::checked(&self.obs, reward, terminated, &self.info)
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn snapshot(&self) -> Snapshot {
        Snapshot::new(MujocoSnapshot {
            task: self.task,
            version: self.version,
            data: self.data.clone(),
            rng: self.rng.clone(),
            seeded: self.seeded,
            ready: self.ready,
            obs: self.obs.clone(),
        })
    }

    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        let s = snapshot.downcast::<MujocoSnapshot>()?;
        if (s.task, s.version) != (self.task, self.version) {
            return Err(EnvError::WrongSnapshot(format!(
                "{:?} {:?}",
                s.task, s.version
            )));
        }
        self.data = s.data.clone();
        self.rng = s.rng.clone();
        (self.seeded, self.ready) = (s.seeded, s.ready);
        self.obs.copy_from_slice(&s.obs);
        Ok(())
    }

    /// `qpos` followed by `qvel`.
    fn state(&self) -> Vec<f64> {
        self.data
            .qpos()
            .iter()
            .chain(self.data.qvel())
            .copied()
            .collect()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let nq = self.init_qpos.len();
        check_state(state, nq + self.init_qvel.len())?;
        if !self.ready {
            self.reset(Some(0))?;
        }
        self.write_state(&state[..nq], &state[nq..]);
        self.observe();
        Ok(())
    }

    /// MuJoCo's own offscreen renderer (EGL: a GPU driver, or Mesa's software one),
    /// 480 × 480 from Gymnasium's default camera, set up at the first frame.
    fn render(&mut self) -> Result<crate::render::Frame, EnvError> {
        if !self.ready {
            return Err(EnvError::NotReset);
        }
        let unavailable = |e: mujoco_rs::renderer::RendererError| {
            EnvError::Unavailable(format!(
                "MuJoCo cannot render here: {e:?}; it renders offscreen through EGL (a GPU \
                 driver, or Mesa's software one: apt-get install libegl1 libgl1-mesa-dri)"
            ))
        };
        RENDERERS.with(|renderers| {
            let mut renderers = renderers.borrow_mut();
            let renderer = match renderers.entry(self.renderer_key) {
                std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::hash_map::Entry::Vacant(e) => e.insert(
                    mujoco_rs::renderer::MjRenderer::builder()
                        .width(FRAME_SIZE)
                        .height(FRAME_SIZE)
                        .camera(camera(self.task, self.version, &self.model, &self.data))
                        .build(&self.model)
                        .map_err(unavailable)?,
                ),
            };
            if let Some(id) = self.camera_id {
                let cam = renderer.camera_mut();
                cam.type_ = MjtCamera::mjCAMERA_FIXED as i32;
                cam.fixedcamid = id;
            }
            renderer.sync_data(&mut self.data).map_err(unavailable)?;
            renderer.render().map_err(unavailable)?;
            let rgb = renderer
                .rgb_flat()
                .ok_or_else(|| EnvError::Unavailable("MuJoCo's renderer gave no RGB".into()))?;
            Ok(crate::render::Frame {
                width: FRAME_SIZE as usize,
                height: FRAME_SIZE as usize,
                rgb: rgb.to_vec(),
            })
        })
    }

    fn set_camera(&mut self, name: &str) -> Result<(), EnvError> {
        let missing = || EnvError::Unavailable(format!("the model has no camera `{name}`"));
        // (A NUL byte cannot be in a MuJoCo name; mujoco-rs would panic on it.)
        if name.contains('\0') {
            return Err(missing());
        }
        let id = self
            .model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, name)
            .ok_or_else(missing)?;
        self.camera_id = Some(id as i32);
        Ok(())
    }

    /// Gymnasium's `metadata["render_fps"]`: `round(1 / dt)`.
    fn render_fps(&self) -> Option<f64> {
        Some((1.0 / self.dt()).round())
    }
}

impl Drop for Locomotion {
    fn drop(&mut self) {
        // Its renderer, where it rendered on this thread (a thread ending drops its own).
        let _ = RENDERERS.try_with(|r| r.borrow_mut().remove(&self.renderer_key));
    }
}

/// What a MuJoCo snapshot holds: a copy of the whole `mjData` and the RNG.
struct MujocoSnapshot {
    task: Task,
    version: Version,
    data: MjData<Arc<MjModel>>,
    rng: NumpyRng,
    seeded: bool,
    ready: bool,
    obs: Vec<f64>,
}

// SAFETY note: a snapshot is shared read-only (Arc) and cloned into environments; the
// copy it holds is never mutated after creation.
#[allow(unsafe_code)]
unsafe impl Sync for MujocoSnapshot {}

//! LunarLander-v3 and LunarLanderContinuous-v3, as Gymnasium's `lunar_lander.py`
//! (without wind, which is off by default).

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use wrapped2d::b2;
use wrapped2d::dynamics::world::callbacks::{ContactAccess, ContactListener};
use wrapped2d::user_data::{UserData, UserDataTypes};

use super::{EpisodeRecord, Outline, outlines, vec2 as v};
use crate::env::{Env, EnvError, Info, Snapshot, Transition};
use crate::render::{Canvas, Frame, Rgb};
use crate::space::{Action, Dtype, Space};

const FPS: f64 = 50.0;
const SCALE: f64 = 30.0;
const MAIN_ENGINE_POWER: f64 = 13.0;
const SIDE_ENGINE_POWER: f64 = 0.6;
const INITIAL_RANDOM: f64 = 1000.0;
const LANDER_POLY: [(f64, f64); 6] = [
    (-14.0, 17.0),
    (-17.0, 0.0),
    (-17.0, -10.0),
    (17.0, -10.0),
    (17.0, 0.0),
    (14.0, 17.0),
];
const LEG_AWAY: f64 = 20.0;
const LEG_DOWN: f64 = 18.0;
const LEG_W: f64 = 2.0;
const LEG_H: f64 = 8.0;
const LEG_SPRING_TORQUE: f64 = 40.0;
const SIDE_ENGINE_HEIGHT: f64 = 14.0;
const SIDE_ENGINE_AWAY: f64 = 12.0;
const MAIN_ENGINE_Y_LOCATION: f64 = 4.0;
const VIEWPORT_W: f64 = 600.0;
const VIEWPORT_H: f64 = 400.0;
const GRAVITY: f64 = -10.0;
const CHUNKS: usize = 11;

/// Body tags stored as Box2D user data.
struct Tags;

impl UserDataTypes for Tags {
    type BodyData = u8;
    type JointData = ();
    type FixtureData = ();
}

const TAG_MOON: u8 = 0;
const TAG_LANDER: u8 = 1;
const TAG_LEG: [u8; 2] = [2, 3];
const TAG_PARTICLE: u8 = 4;

/// The lander's and the legs' fill and outline colours (Gymnasium's `color1`, `color2`).
const LANDER_COLORS: (Rgb, Rgb) = ((128, 102, 230), (77, 77, 128));

/// Flags the contact listener sets (Gymnasium's `ContactDetector`).
#[derive(Default)]
struct Contacts {
    game_over: AtomicBool,
    leg: [AtomicBool; 2],
}

struct Detector(Arc<Contacts>);

impl ContactListener<Tags> for Detector {
    fn begin_contact(&mut self, c: ContactAccess<Tags>) {
        let (a, b) = (*c.body_a.user_data(), *c.body_b.user_data());
        if a == TAG_LANDER || b == TAG_LANDER {
            self.0.game_over.store(true, Ordering::Relaxed);
        }
        for (i, tag) in TAG_LEG.iter().enumerate() {
            if a == *tag || b == *tag {
                self.0.leg[i].store(true, Ordering::Relaxed);
            }
        }
    }

    fn end_contact(&mut self, c: ContactAccess<Tags>) {
        let (a, b) = (*c.body_a.user_data(), *c.body_b.user_data());
        for (i, tag) in TAG_LEG.iter().enumerate() {
            if a == *tag || b == *tag {
                self.0.leg[i].store(false, Ordering::Relaxed);
            }
        }
    }
}

/// One puff of exhaust, made only when rendering (Gymnasium's `_create_particle`): a
/// small ball that collides with the ground alone and fades as frames are drawn.
struct Particle {
    body: b2::BodyHandle,
    ttl: f64,
}

/// The Box2D world of one episode.
struct World {
    world: b2::World<Tags>,
    lander: b2::BodyHandle,
    legs: [b2::BodyHandle; 2],
    contacts: Arc<Contacts>,
    helipad_y: f64,
    prev_shaping: Option<f64>,
    /// What only the pictures show: the sky above the terrain (quadrilaterals), the
    /// flags' x, the exhaust (oldest first).
    sky: Vec<[(f64, f64); 4]>,
    helipad_x: [f64; 2],
    particles: VecDeque<Particle>,
}

impl World {
    /// Gymnasium's `_create_particle` followed by the impulse it gives the particle.
    fn emit(&mut self, (x, y): (f64, f64), mass: f64, ttl: f64, impulse: (f64, f64)) {
        let def = b2::BodyDef {
            body_type: b2::BodyType::Dynamic,
            position: v(x, y),
            ..b2::BodyDef::new()
        };
        let body = self.world.create_body_with(&def, TAG_PARTICLE);
        let mut fixture = b2::FixtureDef {
            density: mass as f32,
            friction: 0.1,
            restitution: 0.3,
            ..b2::FixtureDef::new()
        };
        fixture.filter.category_bits = 0x0100;
        fixture.filter.mask_bits = 0x001;
        let mut shape = b2::CircleShape::new();
        shape.set_radius((2.0 / SCALE) as f32);
        self.world
            .body_mut(body)
            .create_fixture(&shape, &mut fixture);
        self.particles.push_back(Particle { body, ttl });
        self.clean_particles();
        self.world
            .body_mut(body)
            .apply_linear_impulse(&v(impulse.0, impulse.1), &v(x, y), true);
    }

    /// Destroys the faded particles at the front (Gymnasium's `_clean_particles(False)`).
    fn clean_particles(&mut self) {
        while self.particles.front().is_some_and(|p| p.ttl < 0.0) {
            if let Some(p) = self.particles.pop_front() {
                self.world.destroy_body(p.body);
            }
        }
    }

    /// Gymnasium's `render`: fade the exhaust, then draw sky, exhaust, lander, legs
    /// and flags on the white moon.
    fn draw(&mut self) -> Frame {
        let channel = |x: f64| (x.max(0.2) * 255.0) as u8;
        let mut colors = Vec::with_capacity(self.particles.len());
        for p in &mut self.particles {
            p.ttl -= 0.15;
            let c = (
                channel(0.15 + p.ttl),
                channel(0.5 * p.ttl),
                channel(0.5 * p.ttl),
            );
            colors.push((p.body, c));
        }
        let faded = self.particles.iter().take_while(|p| p.ttl < 0.0).count();
        colors.drain(..faded);
        self.clean_particles();
        let mut canvas = Canvas::new(VIEWPORT_W as usize, VIEWPORT_H as usize, (255, 255, 255));
        for quad in &self.sky {
            let scaled: Vec<(f64, f64)> =
                quad.iter().map(|&(x, y)| (x * SCALE, y * SCALE)).collect();
            canvas.polygon(&scaled, (0, 0, 0));
            canvas.aapolygon(&scaled, (0, 0, 0));
        }
        let bodies = colors
            .into_iter()
            .map(|(b, c)| (b, (c, c)))
            .chain([self.lander, self.legs[0], self.legs[1]].map(|b| (b, LANDER_COLORS)));
        for (body, (fill, edge)) in bodies.collect::<Vec<_>>() {
            for outline in outlines(&self.world, body, SCALE as f32) {
                match outline {
                    Outline::Circle(centre, radius) => {
                        canvas.circle(centre, radius, fill);
                        canvas.circle(centre, radius, edge);
                    }
                    Outline::Polygon(mut path) => {
                        canvas.polygon(&path, fill);
                        canvas.aapolygon(&path, fill);
                        path.push(path[0]);
                        canvas.aalines(&path, edge);
                    }
                    Outline::Edge(..) => {}
                }
                // Gymnasium draws the flags once per fixture drawn.
                for x in self.helipad_x {
                    let x = x * SCALE;
                    let flagy1 = self.helipad_y * SCALE;
                    let flagy2 = flagy1 + 50.0;
                    canvas.line((x, flagy1), (x, flagy2), (255, 255, 255));
                    let flag = [(x, flagy2), (x, flagy2 - 10.0), (x + 25.0, flagy2 - 5.0)];
                    canvas.polygon(&flag, (204, 204, 0));
                    canvas.aapolygon(&flag, (204, 204, 0));
                }
            }
        }
        canvas.into_flipped()
    }
}

// SAFETY: the world, its bodies, joints, fixtures and the listener are owned by this
// value alone and are never shared (World is not Sync and exposes no references);
// Box2D keeps no global or thread-local mutable state (its allocators live in the
// world), so moving the whole world to another thread is sound.
#[allow(unsafe_code)]
unsafe impl Send for World {}

/// A recorded action, for replay.
#[derive(Clone, Debug, PartialEq)]
enum Recorded {
    Discrete(usize),
    Continuous([f64; 2]),
}

/// LunarLander: land between the flags. Discrete(4) (noop, left, main, right) or, when
/// continuous, Box([−1, 1]²) (main throttle, lateral).
pub struct LunarLander {
    continuous: bool,
    /// Gymnasium's `render_mode is not None`: the engines then emit particles.
    rendering: bool,
    /// The RNG, and the RNG at the start of the episode with the actions since.
    record: EpisodeRecord<Recorded>,
    world: Option<World>,
    state: [f64; 8],
    obs: Vec<f64>,
    info: Info,
    observation_space: Space,
    action_space: Space,
}

impl LunarLander {
    /// A lander with discrete (`continuous = false`) or continuous engines.
    pub fn new(continuous: bool) -> Self {
        let low = [
            -2.5,
            -2.5,
            -10.0,
            -10.0,
            -2.0 * std::f64::consts::PI,
            -10.0,
            -0.0,
            -0.0,
        ];
        let high = [
            2.5,
            2.5,
            10.0,
            10.0,
            2.0 * std::f64::consts::PI,
            10.0,
            1.0,
            1.0,
        ];
        Self {
            continuous,
            rendering: false,
            record: EpisodeRecord::new(),
            world: None,
            state: [0.0; 8],
            obs: vec![0.0; 8],
            info: Info::default(),
            observation_space: Space::Box {
                low: low.iter().map(|&x| x as f32 as f64).collect(),
                high: high.iter().map(|&x| x as f32 as f64).collect(),
                dtype: Dtype::F32,
            },
            action_space: if continuous {
                Space::uniform_box(-1.0, 1.0, 2)
            } else {
                Space::Discrete { n: 4 }
            },
        }
    }

    /// Builds the terrain, the lander and its legs (Gymnasium's `reset` before its
    /// final no-op step).
    fn build_world(&mut self) {
        let rng = &mut self.record.rng;
        let mut world = b2::World::<Tags>::new(&v(0.0, GRAVITY));
        let contacts = Arc::new(Contacts::default());
        world.set_contact_listener(Box::new(Detector(contacts.clone())));
        let w = VIEWPORT_W / SCALE;
        let h = VIEWPORT_H / SCALE;
        let mut height: Vec<f64> = (0..=CHUNKS).map(|_| rng.uniform(0.0, h / 2.0)).collect();
        let chunk_x: Vec<f64> = (0..CHUNKS)
            .map(|i| w / (CHUNKS as f64 - 1.0) * i as f64)
            .collect();
        let helipad_y = h / 4.0;
        height[CHUNKS / 2 - 2..=CHUNKS / 2 + 2].fill(helipad_y);
        // height[i - 1] wraps to the last element for i = 0, as Python indexing does.
        let smooth_y: Vec<f64> = (0..CHUNKS)
            .map(|i| 0.33 * (height[(i + CHUNKS) % (CHUNKS + 1)] + height[i] + height[i + 1]))
            .collect();
        let sky = (0..CHUNKS - 1)
            .map(|i| {
                let (p1, p2) = ((chunk_x[i], smooth_y[i]), (chunk_x[i + 1], smooth_y[i + 1]));
                [p1, p2, (p2.0, h), (p1.0, h)]
            })
            .collect();
        let helipad_x = [chunk_x[CHUNKS / 2 - 1], chunk_x[CHUNKS / 2 + 1]];
        let moon = world.create_body_with(&b2::BodyDef::new(), TAG_MOON);
        {
            let mut body = world.body_mut(moon);
            // `shapes=edgeShape(...)` makes a fixture with the default definition.
            body.create_fixture(
                &b2::EdgeShape::new_with(&v(0.0, 0.0), &v(w, 0.0)),
                &mut b2::FixtureDef::new(),
            );
            for i in 0..CHUNKS - 1 {
                let edge = b2::EdgeShape::new_with(
                    &v(chunk_x[i], smooth_y[i]),
                    &v(chunk_x[i + 1], smooth_y[i + 1]),
                );
                body.create_fixture(
                    &edge,
                    &mut b2::FixtureDef {
                        density: 0.0,
                        friction: 0.1,
                        ..b2::FixtureDef::new()
                    },
                );
            }
        }
        let (initial_x, initial_y) = (VIEWPORT_W / SCALE / 2.0, VIEWPORT_H / SCALE);
        let dynamic = |x: f64, y: f64, angle: f64| b2::BodyDef {
            body_type: b2::BodyType::Dynamic,
            position: v(x, y),
            angle: angle as f32,
            ..b2::BodyDef::new()
        };
        let lander = world.create_body_with(&dynamic(initial_x, initial_y, 0.0), TAG_LANDER);
        {
            let points: Vec<b2::Vec2> = LANDER_POLY
                .iter()
                .map(|&(x, y)| v(x / SCALE, y / SCALE))
                .collect();
            let mut def = b2::FixtureDef {
                density: 5.0,
                friction: 0.1,
                restitution: 0.0,
                ..b2::FixtureDef::new()
            };
            def.filter.category_bits = 0x0010;
            def.filter.mask_bits = 0x001;
            let mut body = world.body_mut(lander);
            body.create_fixture(&b2::PolygonShape::new_with(&points), &mut def);
            let force = v(
                rng.uniform(-INITIAL_RANDOM, INITIAL_RANDOM),
                rng.uniform(-INITIAL_RANDOM, INITIAL_RANDOM),
            );
            body.apply_force_to_center(&force, true);
        }
        let mut legs = [lander; 2];
        for (k, i) in [-1.0f64, 1.0].into_iter().enumerate() {
            let leg = world.create_body_with(
                &dynamic(initial_x - i * LEG_AWAY / SCALE, initial_y, i * 0.05),
                TAG_LEG[k],
            );
            {
                let mut def = b2::FixtureDef {
                    density: 1.0,
                    restitution: 0.0,
                    ..b2::FixtureDef::new()
                };
                def.filter.category_bits = 0x0020;
                def.filter.mask_bits = 0x001;
                world.body_mut(leg).create_fixture(
                    &b2::PolygonShape::new_box((LEG_W / SCALE) as f32, (LEG_H / SCALE) as f32),
                    &mut def,
                );
            }
            let mut joint = b2::RevoluteJointDef::new(lander, leg);
            joint.local_anchor_a = v(0.0, 0.0);
            joint.local_anchor_b = v(i * LEG_AWAY / SCALE, LEG_DOWN / SCALE);
            // pybox2d's joint definition sets the reference angle from the bodies.
            joint.reference_angle = (i * 0.05) as f32;
            joint.enable_motor = true;
            joint.enable_limit = true;
            joint.max_motor_torque = LEG_SPRING_TORQUE as f32;
            joint.motor_speed = (0.3 * i) as f32;
            if i < 0.0 {
                joint.lower_angle = (0.9 - 0.5) as f32;
                joint.upper_angle = 0.9;
            } else {
                joint.lower_angle = -0.9;
                joint.upper_angle = (-0.9 + 0.5) as f32;
            }
            world.create_joint(&joint);
            legs[k] = leg;
        }
        self.world = Some(World {
            world,
            lander,
            legs,
            contacts,
            helipad_y,
            prev_shaping: None,
            sky,
            helipad_x,
            particles: VecDeque::new(),
        });
    }

    /// One physics step with a checked action; returns (reward, terminated).
    fn advance(&mut self, action: &Recorded) -> (f64, bool) {
        let rng = &mut self.record.rng;
        let w = self.world.as_mut().expect("advance after build_world");
        let (angle, position) = {
            let body = w.world.body(w.lander);
            (body.angle() as f64, *body.position())
        };
        let (px, py) = (position.x as f64, position.y as f64);
        let tip = (angle.sin(), angle.cos());
        let side = (-tip.1, tip.0);
        let dispersion = [
            rng.uniform(-1.0, 1.0) / SCALE,
            rng.uniform(-1.0, 1.0) / SCALE,
        ];
        let mut m_power = 0.0;
        let main = match action {
            Recorded::Continuous(a) => a[0] > 0.0,
            Recorded::Discrete(a) => *a == 2,
        };
        if main {
            m_power = match action {
                Recorded::Continuous(a) => (a[0].clamp(0.0, 1.0) + 1.0) * 0.5,
                Recorded::Discrete(_) => 1.0,
            };
            let ox = tip.0 * (MAIN_ENGINE_Y_LOCATION / SCALE + 2.0 * dispersion[0])
                + side.0 * dispersion[1];
            let oy = -tip.1 * (MAIN_ENGINE_Y_LOCATION / SCALE + 2.0 * dispersion[0])
                - side.1 * dispersion[1];
            let (ix, iy) = (px + ox, py + oy);
            if self.rendering {
                let push = (
                    ox * MAIN_ENGINE_POWER * m_power,
                    oy * MAIN_ENGINE_POWER * m_power,
                );
                // 3.5: Gymnasium's particle mass for the main engine.
                w.emit((ix, iy), 3.5, m_power, push);
            }
            let impulse_pos = v(ix, iy);
            let impulse = v(
                -ox * MAIN_ENGINE_POWER * m_power,
                -oy * MAIN_ENGINE_POWER * m_power,
            );
            w.world
                .body_mut(w.lander)
                .apply_linear_impulse(&impulse, &impulse_pos, true);
        }
        let mut s_power = 0.0;
        let lateral = match action {
            Recorded::Continuous(a) => a[1].abs() > 0.5,
            Recorded::Discrete(a) => *a == 1 || *a == 3,
        };
        if lateral {
            let direction = match action {
                Recorded::Continuous(a) => {
                    s_power = a[1].abs().clamp(0.5, 1.0);
                    a[1].signum()
                }
                Recorded::Discrete(a) => {
                    s_power = 1.0;
                    *a as f64 - 2.0
                }
            };
            let ox = tip.0 * dispersion[0]
                + side.0 * (3.0 * dispersion[1] + direction * SIDE_ENGINE_AWAY / SCALE);
            let oy = -tip.1 * dispersion[0]
                - side.1 * (3.0 * dispersion[1] + direction * SIDE_ENGINE_AWAY / SCALE);
            let (ix, iy) = (
                px + ox - tip.0 * 17.0 / SCALE,
                py + oy + tip.1 * SIDE_ENGINE_HEIGHT / SCALE,
            );
            if self.rendering {
                let push = (
                    ox * SIDE_ENGINE_POWER * s_power,
                    oy * SIDE_ENGINE_POWER * s_power,
                );
                w.emit((ix, iy), 0.7, s_power, push);
            }
            let impulse_pos = v(ix, iy);
            let impulse = v(
                -ox * SIDE_ENGINE_POWER * s_power,
                -oy * SIDE_ENGINE_POWER * s_power,
            );
            w.world
                .body_mut(w.lander)
                .apply_linear_impulse(&impulse, &impulse_pos, true);
        }
        w.world.step((1.0 / FPS) as f32, 6 * 30, 2 * 30);
        let (pos, vel, angle, angular, awake) = {
            let body = w.world.body(w.lander);
            (
                *body.position(),
                *body.linear_velocity(),
                body.angle() as f64,
                body.angular_velocity() as f64,
                body.is_awake(),
            )
        };
        let leg = |i: usize| {
            if w.contacts.leg[i].load(Ordering::Relaxed) {
                1.0
            } else {
                0.0
            }
        };
        let state = [
            (pos.x as f64 - VIEWPORT_W / SCALE / 2.0) / (VIEWPORT_W / SCALE / 2.0),
            (pos.y as f64 - (w.helipad_y + LEG_DOWN / SCALE)) / (VIEWPORT_H / SCALE / 2.0),
            vel.x as f64 * (VIEWPORT_W / SCALE / 2.0) / FPS,
            vel.y as f64 * (VIEWPORT_H / SCALE / 2.0) / FPS,
            angle,
            20.0 * angular / FPS,
            leg(0),
            leg(1),
        ];
        let shaping = -100.0 * (state[0] * state[0] + state[1] * state[1]).sqrt()
            - 100.0 * (state[2] * state[2] + state[3] * state[3]).sqrt()
            - 100.0 * state[4].abs()
            + 10.0 * state[6]
            + 10.0 * state[7];
        let mut reward = match w.prev_shaping {
            Some(prev) => shaping - prev,
            None => 0.0,
        };
        w.prev_shaping = Some(shaping);
        reward -= m_power * 0.3;
        reward -= s_power * 0.03;
        let mut terminated = false;
        if w.contacts.game_over.load(Ordering::Relaxed) || state[0].abs() >= 1.0 {
            terminated = true;
            reward = -100.0;
        }
        if !awake {
            terminated = true;
            reward = 100.0;
        }
        self.state = state;
        for (o, s) in self.obs.iter_mut().zip(state) {
            *o = s as f32 as f64;
        }
        (reward, terminated)
    }

    /// Starts an episode from the current RNG: terrain, lander, then one no-op step.
    fn start_episode(&mut self) {
        self.record.begin_episode();
        self.build_world();
        let noop = if self.continuous {
            Recorded::Continuous([0.0, 0.0])
        } else {
            Recorded::Discrete(0)
        };
        self.advance(&noop);
    }

    fn record(&self, action: Action<'_>) -> Recorded {
        match action {
            Action::Discrete(a) => Recorded::Discrete(a),
            // Gymnasium clips the float32 action to [−1, 1] and casts it to float64.
            Action::Continuous(a) => Recorded::Continuous([
                (a[0] as f32).clamp(-1.0, 1.0) as f64,
                (a[1] as f32).clamp(-1.0, 1.0) as f64,
            ]),
            Action::MultiDiscrete(_) => unreachable!("checked against the action space"),
        }
    }
}

impl Env for LunarLander {
    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        self.record.reseed(seed);
        self.start_episode();
        Ok((&self.obs, &self.info))
    }

    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        if self.world.is_none() {
            return Err(EnvError::NotReset);
        }
        self.action_space.check_action(&action)?;
        let recorded = self.record(action);
        let (reward, terminated) = self.advance(&recorded);
        self.record.actions.push(recorded);
        Transition::checked(&self.obs, reward, terminated, &self.info)
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn snapshot(&self) -> Snapshot {
        self.record
            .snapshot(u8::from(self.continuous), self.world.is_some())
    }

    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        match self
            .record
            .restore(snapshot, u8::from(self.continuous), "LunarLander")?
        {
            None => self.world = None,
            Some(actions) => {
                self.start_episode();
                for action in &actions {
                    self.advance(action);
                }
                self.record.actions = actions;
            }
        }
        Ok(())
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, _state: &[f64]) -> Result<(), EnvError> {
        Err(EnvError::InvalidState(
            "a Box2D world has no settable state vector; use snapshot/restore".into(),
        ))
    }

    /// Restoring a snapshot replays the episode's physics, particles included, but not
    /// the frames drawn since: the replayed exhaust starts unfaded.
    fn render(&mut self) -> Result<Frame, EnvError> {
        Ok(self.world.as_mut().ok_or(EnvError::NotReset)?.draw())
    }

    fn set_rendering(&mut self, rendering: bool) {
        self.rendering = rendering;
    }

    fn render_fps(&self) -> Option<f64> {
        Some(FPS)
    }
}

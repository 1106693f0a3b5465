//! BipedalWalker-v3 and BipedalWalkerHardcore-v3, as Gymnasium's `bipedal_walker.py`.
//!
//! Two deliberate details: actions are read as `float32` (the dtype of Gymnasium's
//! action space), and the reward's torque cost is computed in `float32` as NumPy 2
//! does when a Python float meets a `float32` action; every episode starts from a
//! fresh Box2D world (Gymnasium reuses one world across resets, whose recycled
//! broad-phase proxies would make an episode depend on the env's past episodes).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use wrapped2d::b2;
use wrapped2d::dynamics::world::callbacks::{ContactAccess, ContactListener};
use wrapped2d::user_data::{UserData, UserDataTypes};

use super::{EpisodeRecord, Outline, np_sign, outlines, vec2};
use crate::env::{Env, EnvError, Info, Snapshot, Transition};
use crate::render::{Canvas, Frame, Rgb};
use crate::space::{Action, Dtype, Space};

const FPS: f64 = 50.0;
const SCALE: f64 = 30.0;
const MOTORS_TORQUE: f32 = 80.0;
const SPEED_HIP: f32 = 4.0;
const SPEED_KNEE: f32 = 6.0;
const LIDAR_RANGE: f64 = 160.0 / SCALE;
const LIDAR_RAYS: usize = 10;
const INITIAL_RANDOM: f64 = 5.0;
const HULL_POLY: [(f64, f64); 5] = [
    (-30.0, 9.0),
    (6.0, 9.0),
    (34.0, 1.0),
    (34.0, -8.0),
    (-30.0, -8.0),
];
const LEG_DOWN: f64 = -8.0 / SCALE;
const LEG_W: f64 = 8.0 / SCALE;
const LEG_H: f64 = 34.0 / SCALE;
const VIEWPORT_W: f64 = 600.0;
const VIEWPORT_H: f64 = 400.0;
const TERRAIN_STEP: f64 = 14.0 / SCALE;
const TERRAIN_LENGTH: usize = 200;
const TERRAIN_HEIGHT: f64 = VIEWPORT_H / SCALE / 4.0;
const TERRAIN_GRASS: i64 = 10;
const TERRAIN_STARTPAD: i64 = 20;
const FRICTION: f32 = 2.5;
/// Clouds are only drawn, but making them draws from the RNG (11 numbers each).
const CLOUDS: usize = TERRAIN_LENGTH / 20;

/// Body tags stored as Box2D user data.
struct Tags;

impl UserDataTypes for Tags {
    type BodyData = u8;
    type JointData = ();
    type FixtureData = ();
}

const TAG_TERRAIN: u8 = 0;
const TAG_HULL: u8 = 1;
/// Legs are tagged 2 + their index in Gymnasium's `legs` list: upper, lower, upper,
/// lower; only the lower legs (1 and 3) report ground contact.
const TAG_LEG0: u8 = 2;
const LOWER_LEGS: [usize; 2] = [1, 3];

/// Flags the contact listener sets (Gymnasium's `ContactDetector`).
#[derive(Default)]
struct Contacts {
    game_over: AtomicBool,
    ground_contact: [AtomicBool; 2],
}

struct Detector(Arc<Contacts>);

impl Detector {
    fn set_legs(&self, c: &ContactAccess<Tags>, touching: bool) {
        let (a, b) = (*c.body_a.user_data(), *c.body_b.user_data());
        for (k, leg) in LOWER_LEGS.iter().enumerate() {
            let tag = TAG_LEG0 + *leg as u8;
            if a == tag || b == tag {
                self.0.ground_contact[k].store(touching, Ordering::Relaxed);
            }
        }
    }
}

impl ContactListener<Tags> for Detector {
    fn begin_contact(&mut self, c: ContactAccess<Tags>) {
        let (a, b) = (*c.body_a.user_data(), *c.body_b.user_data());
        if a == TAG_HULL || b == TAG_HULL {
            self.0.game_over.store(true, Ordering::Relaxed);
        }
        self.set_legs(&c, true);
    }

    fn end_contact(&mut self, c: ContactAccess<Tags>) {
        self.set_legs(&c, false);
    }
}

/// The Box2D world of one episode.
struct World {
    world: b2::World<Tags>,
    hull: b2::BodyHandle,
    /// Hip, knee, hip, knee (Gymnasium's `joints`).
    joints: [b2::JointHandle; 4],
    contacts: Arc<Contacts>,
    prev_shaping: Option<f64>,
    /// What only the pictures show (Gymnasium's names).
    scene: Scene,
}

/// A cloud's five points and its x extent (Gymnasium's `cloud_poly` entries).
type Cloud = ([(f64, f64); 5], f64, f64);

/// Gymnasium's drawing state: the bodies in `drawlist` order with their colours, the
/// ground under the surface, the clouds, the lidar rays of the last step, the scroll.
struct Scene {
    drawlist: Vec<(b2::BodyHandle, (Rgb, Rgb))>,
    terrain_poly: Vec<[(f64, f64); 4]>,
    clouds: Vec<Cloud>,
    /// Each ray's start and where it stopped.
    lidar: [((f64, f64), (f64, f64)); LIDAR_RAYS],
    scroll: f64,
    /// Which ray the next frame shows (Gymnasium's `lidar_render`).
    lidar_render: usize,
}

impl Scene {
    /// Gymnasium's `render`: a surface as wide as the walked distance, drawn in world
    /// pixels, flipped, its last `VIEWPORT_W` columns kept.
    fn draw(&mut self, world: &b2::World<Tags>) -> Frame {
        let (w, h) = (VIEWPORT_W, VIEWPORT_H);
        let scroll = self.scroll;
        let mut canvas = Canvas::new(
            (w + scroll.max(0.0) * SCALE) as usize,
            h as usize,
            (0, 0, 0),
        );
        let sky = [
            (scroll * SCALE, 0.0),
            (scroll * SCALE + w, 0.0),
            (scroll * SCALE + w, h),
            (scroll * SCALE, h),
        ];
        canvas.polygon(&sky, (215, 215, 255));
        for (poly, x1, x2) in &self.clouds {
            if *x2 < scroll / 2.0 || *x1 > scroll / 2.0 + w / SCALE {
                continue;
            }
            let points: Vec<(f64, f64)> = poly
                .iter()
                .map(|p| (p.0 * SCALE + scroll * SCALE / 2.0, p.1 * SCALE))
                .collect();
            canvas.polygon(&points, (255, 255, 255));
            canvas.aapolygon(&points, (255, 255, 255));
        }
        for poly in &self.terrain_poly {
            if poly[1].0 < scroll || poly[0].0 > scroll + w / SCALE {
                continue;
            }
            let points: Vec<(f64, f64)> = poly.iter().map(|p| (p.0 * SCALE, p.1 * SCALE)).collect();
            canvas.polygon(&points, (102, 153, 76));
            canvas.aapolygon(&points, (102, 153, 76));
        }
        self.lidar_render = (self.lidar_render + 1) % 100;
        let i = self.lidar_render;
        if i < 2 * LIDAR_RAYS {
            // Python's `lidar[len - i - 1]` for the second sweep: from the last ray back.
            let (p1, p2) = self.lidar[if i < LIDAR_RAYS {
                i
            } else {
                2 * LIDAR_RAYS - 1 - i
            }];
            canvas.line(
                (p1.0 * SCALE, p1.1 * SCALE),
                (p2.0 * SCALE, p2.1 * SCALE),
                (255, 0, 0),
            );
        }
        for &(body, (fill, edge)) in &self.drawlist {
            for outline in outlines(world, body, SCALE as f32) {
                match outline {
                    Outline::Circle(..) => {}
                    Outline::Polygon(mut path) => {
                        canvas.polygon(&path, fill);
                        canvas.aapolygon(&path, fill);
                        path.push(path[0]);
                        canvas.lines(&path, true, edge);
                        canvas.aapolygon(&path, edge);
                    }
                    Outline::Edge(a, b) => canvas.aaline(a, b, fill),
                }
            }
        }
        let flagy1 = TERRAIN_HEIGHT * SCALE;
        let flagy2 = flagy1 + 50.0;
        let x = TERRAIN_STEP * 3.0 * SCALE;
        canvas.aaline((x, flagy1), (x, flagy2), (0, 0, 0));
        let flag = [(x, flagy2), (x, flagy2 - 10.0), (x + 25.0, flagy2 - 5.0)];
        canvas.polygon(&flag, (230, 51, 0));
        canvas.lines(&[flag[0], flag[1], flag[2], flag[0]], false, (0, 0, 0));
        let frame = canvas.into_flipped();
        frame.columns(
            frame.width.saturating_sub(VIEWPORT_W as usize),
            VIEWPORT_W as usize,
        )
    }
}

// SAFETY: as for LunarLander's world — owned by this value alone, never shared, and
// Box2D keeps no global or thread-local mutable state.
#[allow(unsafe_code)]
unsafe impl Send for World {}

/// The terrain states of `_generate_terrain`.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Terrain {
    Grass,
    Stump,
    Stairs,
    Pit,
}

/// BipedalWalker: walk to the far end of the terrain. Box([−1, 1]⁴) actions (hip and
/// knee motor torques of both legs), 24 observations (hull angle and velocities,
/// joint angles and speeds, leg contacts, 10 lidar fractions).
pub struct BipedalWalker {
    hardcore: bool,
    record: EpisodeRecord<[f32; 4]>,
    world: Option<World>,
    obs: Vec<f64>,
    info: Info,
    observation_space: Space,
    action_space: Space,
}

impl BipedalWalker {
    /// The normal walker (`hardcore = false`: gently uneven grass) or the hardcore one
    /// (stumps, stairs and pits).
    pub fn new(hardcore: bool) -> Self {
        let pi = std::f64::consts::PI;
        let mut low = vec![
            -pi, -5.0, -5.0, -5.0, -pi, -5.0, -pi, -5.0, -0.0, -pi, -5.0, -pi, -5.0, -0.0,
        ];
        let mut high = vec![
            pi, 5.0, 5.0, 5.0, pi, 5.0, pi, 5.0, 5.0, pi, 5.0, pi, 5.0, 5.0,
        ];
        low.extend([-1.0; LIDAR_RAYS]);
        high.extend([1.0; LIDAR_RAYS]);
        Self {
            hardcore,
            record: EpisodeRecord::new(),
            world: None,
            obs: vec![0.0; 24],
            info: Info::default(),
            observation_space: Space::Box {
                low: low.iter().map(|&x| x as f32 as f64).collect(),
                high: high.iter().map(|&x| x as f32 as f64).collect(),
                dtype: Dtype::F32,
            },
            action_space: Space::uniform_box(-1.0, 1.0, 4),
        }
    }

    /// Gymnasium's `_generate_terrain`: the surface heights (edges) and, when
    /// hardcore, the obstacle polygons, created in Gymnasium's order.
    /// Returns the terrain bodies in Gymnasium's `terrain` order with their colours,
    /// and the ground polygons under the surface.
    #[allow(clippy::type_complexity)]
    fn generate_terrain(
        &mut self,
        world: &mut b2::World<Tags>,
    ) -> (Vec<(b2::BodyHandle, (Rgb, Rgb))>, Vec<[(f64, f64); 4]>) {
        let mut terrain = Vec::new();
        let mut terrain_poly = Vec::with_capacity(TERRAIN_LENGTH - 1);
        let rng = &mut self.record.rng;
        let mut polygons: Vec<[(f64, f64); 4]> = Vec::new();
        let mut state = Terrain::Grass;
        let mut velocity = 0.0f64;
        let mut y = TERRAIN_HEIGHT;
        let mut counter = TERRAIN_STARTPAD;
        let mut oneshot = false;
        let mut terrain_x = Vec::with_capacity(TERRAIN_LENGTH);
        let mut terrain_y = Vec::with_capacity(TERRAIN_LENGTH);
        let (mut stair_steps, mut stair_width, mut stair_height) = (0i64, 0i64, 0i64);
        let mut original_y = 0.0;
        for i in 0..TERRAIN_LENGTH {
            let x = i as f64 * TERRAIN_STEP;
            terrain_x.push(x);
            match (state, oneshot) {
                (Terrain::Grass, false) => {
                    let sign = (TERRAIN_HEIGHT - y).signum() * f64::from(TERRAIN_HEIGHT != y);
                    velocity = 0.8 * velocity + 0.01 * sign;
                    if i as i64 > TERRAIN_STARTPAD {
                        velocity += rng.uniform(-1.0, 1.0) / SCALE;
                    }
                    y += velocity;
                }
                (Terrain::Pit, true) => {
                    counter = rng.integers(3, 5);
                    let poly = [
                        (x, y),
                        (x + TERRAIN_STEP, y),
                        (x + TERRAIN_STEP, y - 4.0 * TERRAIN_STEP),
                        (x, y - 4.0 * TERRAIN_STEP),
                    ];
                    polygons.push(poly);
                    polygons.push(poly.map(|(px, py)| (px + TERRAIN_STEP * counter as f64, py)));
                    counter += 2;
                    original_y = y;
                }
                (Terrain::Pit, false) => {
                    y = original_y;
                    if counter > 1 {
                        y -= 4.0 * TERRAIN_STEP;
                    }
                }
                (Terrain::Stump, true) => {
                    counter = rng.integers(1, 3);
                    let size = counter as f64 * TERRAIN_STEP;
                    polygons.push([(x, y), (x + size, y), (x + size, y + size), (x, y + size)]);
                }
                (Terrain::Stairs, true) => {
                    stair_height = if rng.random() > 0.5 { 1 } else { -1 };
                    stair_width = rng.integers(4, 5);
                    stair_steps = rng.integers(3, 5);
                    original_y = y;
                    for s in 0..stair_steps {
                        let x0 = x + (s * stair_width) as f64 * TERRAIN_STEP;
                        let x1 = x + ((1 + s) * stair_width) as f64 * TERRAIN_STEP;
                        let y0 = y + (s * stair_height) as f64 * TERRAIN_STEP;
                        let y1 = y + (-1 + s * stair_height) as f64 * TERRAIN_STEP;
                        polygons.push([(x0, y0), (x1, y0), (x1, y1), (x0, y1)]);
                    }
                    counter = stair_steps * stair_width;
                }
                (Terrain::Stairs, false) => {
                    let s = stair_steps * stair_width - counter - stair_height;
                    let n = s as f64 / stair_width as f64;
                    y = original_y + (n * stair_height as f64) * TERRAIN_STEP;
                }
                (Terrain::Grass, true) | (Terrain::Stump, false) => {}
            }
            oneshot = false;
            terrain_y.push(y);
            counter -= 1;
            if counter == 0 {
                counter = rng.integers(TERRAIN_GRASS / 2, TERRAIN_GRASS);
                state = if state == Terrain::Grass && self.hardcore {
                    // `GRASS, STUMP, STAIRS, PIT, _STATES_ = range(5)`: integers(1, 4).
                    match rng.integers(1, 4) {
                        1 => Terrain::Stump,
                        2 => Terrain::Stairs,
                        _ => Terrain::Pit,
                    }
                } else {
                    Terrain::Grass
                };
                oneshot = true;
            }
            // Obstacles are created as they are generated, before the surface edges.
            for poly in polygons.drain(..) {
                let points = poly.map(|(px, py)| vec2(px, py));
                let body = world.create_body_with(&b2::BodyDef::new(), TAG_TERRAIN);
                world.body_mut(body).create_fixture(
                    &b2::PolygonShape::new_with(&points),
                    &mut b2::FixtureDef {
                        friction: FRICTION,
                        ..b2::FixtureDef::new()
                    },
                );
                terrain.push((body, ((255, 255, 255), (153, 153, 153))));
            }
        }
        for i in 0..TERRAIN_LENGTH - 1 {
            let edge = b2::EdgeShape::new_with(
                &vec2(terrain_x[i], terrain_y[i]),
                &vec2(terrain_x[i + 1], terrain_y[i + 1]),
            );
            let body = world.create_body_with(&b2::BodyDef::new(), TAG_TERRAIN);
            let mut def = b2::FixtureDef {
                friction: FRICTION,
                ..b2::FixtureDef::new()
            };
            def.filter.category_bits = 0x0001;
            world.body_mut(body).create_fixture(&edge, &mut def);
            let color = (76, if i % 2 == 0 { 255 } else { 204 }, 76);
            terrain.push((body, (color, color)));
            terrain_poly.push([
                (terrain_x[i], terrain_y[i]),
                (terrain_x[i + 1], terrain_y[i + 1]),
                (terrain_x[i + 1], 0.0),
                (terrain_x[i], 0.0),
            ]);
        }
        terrain.reverse();
        (terrain, terrain_poly)
    }

    /// Gymnasium's `reset` up to its final zero-action step: terrain, clouds, hull
    /// with its random push, legs and joints.
    fn build_world(&mut self) {
        let mut world = b2::World::<Tags>::new(&vec2(0.0, -10.0));
        let contacts = Arc::new(Contacts::default());
        world.set_contact_listener(Box::new(Detector(contacts.clone())));
        let (mut drawlist, terrain_poly) = self.generate_terrain(&mut world);
        let rng = &mut self.record.rng;
        // `_generate_clouds`, its draws in Python's evaluation order.
        let clouds = (0..CLOUDS)
            .map(|_| {
                let x = rng.uniform(0.0, TERRAIN_LENGTH as f64) * TERRAIN_STEP;
                let y = VIEWPORT_H / SCALE * 3.0 / 4.0;
                let poly: [(f64, f64); 5] = std::array::from_fn(|a| {
                    // Gymnasium's 3.14, not π.
                    #[allow(clippy::approx_constant)]
                    let angle = 3.14 * 2.0 * a as f64 / 5.0;
                    let px = x
                        + 15.0 * TERRAIN_STEP * angle.sin()
                        + rng.uniform(0.0, 5.0 * TERRAIN_STEP);
                    let py =
                        y + 5.0 * TERRAIN_STEP * angle.cos() + rng.uniform(0.0, 5.0 * TERRAIN_STEP);
                    (px, py)
                });
                let x1 = poly.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
                let x2 = poly.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
                (poly, x1, x2)
            })
            .collect();
        let init_x = TERRAIN_STEP * TERRAIN_STARTPAD as f64 / 2.0;
        let init_y = TERRAIN_HEIGHT + 2.0 * LEG_H;
        let dynamic = |x: f64, y: f64, angle: f64| b2::BodyDef {
            body_type: b2::BodyType::Dynamic,
            position: vec2(x, y),
            angle: angle as f32,
            ..b2::BodyDef::new()
        };
        let body_fixture = |density: f32, friction: f32| {
            let mut def = b2::FixtureDef {
                density,
                friction,
                restitution: 0.0,
                ..b2::FixtureDef::new()
            };
            def.filter.category_bits = 0x0020;
            def.filter.mask_bits = 0x001;
            def
        };
        let hull = world.create_body_with(&dynamic(init_x, init_y, 0.0), TAG_HULL);
        {
            let points = HULL_POLY.map(|(x, y)| vec2(x / SCALE, y / SCALE));
            let mut body = world.body_mut(hull);
            body.create_fixture(
                &b2::PolygonShape::new_with(&points),
                &mut body_fixture(5.0, 0.1),
            );
            let push = rng.uniform(-INITIAL_RANDOM, INITIAL_RANDOM);
            body.apply_force_to_center(&vec2(push, 0.0), true);
        }
        let default_friction = b2::FixtureDef::new().friction;
        let mut joints = Vec::with_capacity(4);
        for (side, i) in [-1.0f64, 1.0].into_iter().enumerate() {
            let shade = |c: f64| (c - i * 25.0) as u8;
            let colors = (
                (shade(153.0), shade(76.0), shade(127.0)),
                (shade(102.0), shade(51.0), shade(76.0)),
            );
            let upper = world.create_body_with(
                &dynamic(init_x, init_y - LEG_H / 2.0 - LEG_DOWN, i * 0.05),
                TAG_LEG0 + 2 * side as u8,
            );
            world.body_mut(upper).create_fixture(
                &b2::PolygonShape::new_box((LEG_W / 2.0) as f32, (LEG_H / 2.0) as f32),
                &mut body_fixture(1.0, default_friction),
            );
            let mut hip = b2::RevoluteJointDef::new(hull, upper);
            hip.local_anchor_a = vec2(0.0, LEG_DOWN);
            hip.local_anchor_b = vec2(0.0, LEG_H / 2.0);
            // pybox2d's joint definition sets the reference angle from the bodies
            // (the knee's two bodies share one angle).
            hip.reference_angle = (i * 0.05) as f32;
            hip.enable_motor = true;
            hip.enable_limit = true;
            hip.max_motor_torque = MOTORS_TORQUE;
            hip.motor_speed = i as f32;
            hip.lower_angle = -0.8;
            hip.upper_angle = 1.1;
            joints.push(world.create_joint(&hip));
            drawlist.push((upper, colors));

            let lower = world.create_body_with(
                &dynamic(init_x, init_y - LEG_H * 3.0 / 2.0 - LEG_DOWN, i * 0.05),
                TAG_LEG0 + 2 * side as u8 + 1,
            );
            world.body_mut(lower).create_fixture(
                &b2::PolygonShape::new_box((0.8 * LEG_W / 2.0) as f32, (LEG_H / 2.0) as f32),
                &mut body_fixture(1.0, default_friction),
            );
            let mut knee = b2::RevoluteJointDef::new(upper, lower);
            knee.local_anchor_a = vec2(0.0, -LEG_H / 2.0);
            knee.local_anchor_b = vec2(0.0, LEG_H / 2.0);
            knee.enable_motor = true;
            knee.enable_limit = true;
            knee.max_motor_torque = MOTORS_TORQUE;
            knee.motor_speed = 1.0;
            knee.lower_angle = -1.6;
            knee.upper_angle = -0.1;
            joints.push(world.create_joint(&knee));
            drawlist.push((lower, colors));
        }
        drawlist.push((hull, ((127, 51, 229), (76, 76, 127))));
        self.world = Some(World {
            world,
            hull,
            joints: [joints[0], joints[1], joints[2], joints[3]],
            contacts,
            prev_shaping: None,
            scene: Scene {
                drawlist,
                terrain_poly,
                clouds,
                lidar: [((0.0, 0.0), (0.0, 0.0)); LIDAR_RAYS],
                scroll: 0.0,
                lidar_render: 0,
            },
        });
    }

    /// One physics step with a float32 action; returns (reward, terminated).
    fn advance(&mut self, action: [f32; 4]) -> (f64, bool) {
        let w = self.world.as_mut().expect("advance after build_world");
        for (k, (&a, joint)) in action.iter().zip(w.joints).enumerate() {
            let speed = if k % 2 == 0 { SPEED_HIP } else { SPEED_KNEE };
            let mut joint = w.world.joint_mut(joint);
            if let b2::UnknownJoint::Revolute(j) = &mut **joint {
                j.set_motor_speed(speed * np_sign(a));
                j.set_max_motor_torque(MOTORS_TORQUE * a.abs().clamp(0.0, 1.0));
            }
        }
        w.world.step((1.0 / FPS) as f32, 6 * 30, 2 * 30);

        let (pos, vel, angle, angular) = {
            let body = w.world.body(w.hull);
            (
                *body.position(),
                *body.linear_velocity(),
                body.angle() as f64,
                body.angular_velocity() as f64,
            )
        };
        let mut lidar = [1.0f64; LIDAR_RAYS];
        for (i, fraction) in lidar.iter_mut().enumerate() {
            let ray = 1.5 * i as f64 / 10.0;
            let end = (
                pos.x as f64 + ray.sin() * LIDAR_RANGE,
                pos.y as f64 - ray.cos() * LIDAR_RANGE,
            );
            let p2 = vec2(end.0, end.1);
            let mut stop = end;
            let mut closest =
                |body: b2::BodyHandle, _: b2::FixtureHandle, p: &b2::Vec2, _: &b2::Vec2, f: f32| {
                    // Only the ground (category bit 1) stops a ray.
                    if *w.world.body(body).user_data() != TAG_TERRAIN {
                        return -1.0;
                    }
                    *fraction = f as f64;
                    stop = (p.x as f64, p.y as f64);
                    f
                };
            w.world.ray_cast(&mut closest, &pos, &p2);
            w.scene.lidar[i] = ((pos.x as f64, pos.y as f64), stop);
        }
        w.scene.scroll = pos.x as f64 - VIEWPORT_W / SCALE / 5.0;
        let joint = |k: usize| {
            let joint = w.world.joint(w.joints[k]);
            match &**joint {
                b2::UnknownJoint::Revolute(j) => (j.joint_angle() as f64, j.joint_speed() as f64),
                _ => unreachable!("the walker's joints are revolute"),
            }
        };
        let contact = |k: usize| f64::from(w.contacts.ground_contact[k].load(Ordering::Relaxed));
        let (hip0, knee0, hip1, knee1) = (joint(0), joint(1), joint(2), joint(3));
        let hip = SPEED_HIP as f64;
        let knee = SPEED_KNEE as f64;
        let state: [f64; 14] = [
            angle,
            2.0 * angular / FPS,
            0.3 * vel.x as f64 * (VIEWPORT_W / SCALE) / FPS,
            0.3 * vel.y as f64 * (VIEWPORT_H / SCALE) / FPS,
            hip0.0,
            hip0.1 / hip,
            knee0.0 + 1.0,
            knee0.1 / knee,
            contact(0),
            hip1.0,
            hip1.1 / hip,
            knee1.0 + 1.0,
            knee1.1 / knee,
            contact(1),
        ];
        for (o, s) in self.obs.iter_mut().zip(state.iter().chain(&lidar)) {
            *o = *s as f32 as f64;
        }

        let x = pos.x as f64;
        let shaping = 130.0 * x / SCALE - 5.0 * state[0].abs();
        let shaping_reward = match w.prev_shaping {
            Some(prev) => shaping - prev,
            None => 0.0,
        };
        w.prev_shaping = Some(shaping);
        // NumPy 2: python float − float32 is float32, so the whole cost is in f32.
        let torque_price = (0.00035 * MOTORS_TORQUE as f64) as f32;
        let mut reward = shaping_reward as f32;
        for a in action {
            reward -= torque_price * a.abs().clamp(0.0, 1.0);
        }
        let mut reward = reward as f64;
        let mut terminated = false;
        if w.contacts.game_over.load(Ordering::Relaxed) || x < 0.0 {
            reward = -100.0;
            terminated = true;
        }
        if x > (TERRAIN_LENGTH as f64 - TERRAIN_GRASS as f64) * TERRAIN_STEP {
            terminated = true;
        }
        (reward, terminated)
    }

    /// Starts an episode from the current RNG: world, then the zero-action step.
    fn start_episode(&mut self) {
        self.record.begin_episode();
        self.build_world();
        self.advance([0.0; 4]);
    }
}

impl Env for BipedalWalker {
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
        let Action::Continuous(values) = action else {
            unreachable!("checked against the action space")
        };
        // Gymnasium's action space is float32, and the walker does not clip actions.
        let action = [
            values[0] as f32,
            values[1] as f32,
            values[2] as f32,
            values[3] as f32,
        ];
        let (reward, terminated) = self.advance(action);
        self.record.actions.push(action);
        Transition::checked(&self.obs, reward, terminated, &self.info)
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn snapshot(&self) -> Snapshot {
        self.record
            .snapshot(u8::from(self.hardcore), self.world.is_some())
    }

    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        match self
            .record
            .restore(snapshot, u8::from(self.hardcore), "BipedalWalker")?
        {
            None => self.world = None,
            Some(actions) => {
                self.start_episode();
                for &action in &actions {
                    self.advance(action);
                }
                self.record.actions = actions;
            }
        }
        Ok(())
    }

    fn state(&self) -> Vec<f64> {
        self.obs.clone()
    }

    fn set_state(&mut self, _state: &[f64]) -> Result<(), EnvError> {
        Err(EnvError::InvalidState(
            "a Box2D world has no settable state vector; use snapshot/restore".into(),
        ))
    }

    fn render(&mut self) -> Result<Frame, EnvError> {
        let w = self.world.as_mut().ok_or(EnvError::NotReset)?;
        Ok(w.scene.draw(&w.world))
    }

    fn render_fps(&self) -> Option<f64> {
        Some(FPS)
    }
}

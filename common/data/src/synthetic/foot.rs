//! The physics of one foot: the contact dynamics of stance, the inertial load of swing, and the
//! six-axis F/T sensor in the shank that measures both.
//!
//! # Stance
//! The lower leg (mass `m_l`, a tenth of the robot) is pressed into the terrain by the leg, which
//! carries a share `L(s)` of the body weight over the stance (`s` = time / stance duration, a
//! fast-rising bump whose mean is `W/2 - m_l g`, so that two feet in stance carry the robot). The
//! penetration `d` obeys
//!
//! `m_l d'' = L(s) + m_l g - F_n`,  `F_n = k (d - d_p)^n (1 + c d')` (Hunt-Crossley, `F_n >= 0`),
//!
//! integrated at 8 kHz (semi-implicit Euler), where `d_p` is the permanent sinkage (a share of the
//! deepest indentation, plus sudden settling on rocks and sand). The foot lands with a downward
//! speed, so hard floors ring and may bounce before the load builds up. At `s = 1` the leg pulls
//! up and the stance ends when the foot leaves the ground.
//!
//! The shear force follows the leg's demand (braking, then propulsion, the slope's share of the
//! weight, a lateral push) through the terrain's shear compliance (a first-order lag), limited by
//! Coulomb friction: when it would exceed `mu_s F_n` the foot slides with `mu_k F_n` and a
//! stick-slip vibration, until the demand falls below `mu_k F_n` again.
//!
//! The contact frame is tilted by the local roughness of the terrain; the sensor frame is the
//! shank's, which pitches from about 60 to 15 degrees from the ground normal over the stance, so
//! the axial force `fz` and the shear `fx` mix as the leg rotates. Torques are the force's moment
//! about the sensor (the contact point lies on the ball foot below it, moved inside the contact
//! patch by the centre of pressure), plus the twisting friction of the patch about the normal;
//! soft ground gives a wide patch and so larger torques.
//!
//! # Swing
//! The sensor reads the inertia of the foot below it (tared in the air): about 0.12 kg times
//! the acceleration of a cycloid swing trajectory, a few newtons.
//!
//! # Sensor
//! Band-limited like a real ADC (each output is the mean over its sample interval), with white
//! noise and a slowly drifting bias (an Ornstein-Uhlenbeck process per channel).

use core::f64::consts::PI;

use super::plan::WalkPlan;
use super::terrain::{ContactParameters, Terrain};
use super::{CHANNELS, GRAVITY};
use common::messages::GroundTruth;
use common::random::Noise;

/// Internal integration rate of the contact dynamics, in Hz: fast enough for the stiffest
/// terrain (about 70 Hz ringing on tiles) to be integrated accurately.
const INTEGRATION_RATE_HZ: f64 = 8000.0;
/// Mass of the foot below the sensor, in kg.
const FOOT_MASS_KG: f64 = 0.12;
/// Radius of the ball foot, in m.
const FOOT_RADIUS_M: f64 = 0.03;
/// Distance from the sensor origin to the centre of the ball, along the shank, in m.
const SENSOR_TO_BALL_M: f64 = 0.02;
/// Height of the swing trajectory, in m.
const SWING_HEIGHT_M: f64 = 0.08;
/// Upward pull of the leg once the stance is over, in N.
const LIFT_FORCE_N: f64 = 40.0;
/// Shortest swing the scheduler allows, as a share of the gait's swing time: a stance that ran
/// long delays the next touchdown instead of making the swing impossibly fast.
pub const MIN_SWING_SHARE: f64 = 0.8;
/// Shank pitch from the ground normal at touchdown and at lift-off, in degrees.
const SHANK_TOUCHDOWN_DEG: f64 = 60.0;
const SHANK_LIFTOFF_DEG: f64 = 15.0;
/// Mean of `sqrt(sin(pi s))` over `s` in [0, 1], which normalises the load bump to mean 1.
const BUMP_MEAN: f64 = 0.762_759_872_6;
/// Sensor noise (white) and bias drift (stationary std, time constant), forces then torques.
const NOISE_STD: [f64; 2] = [0.4, 0.01];
const BIAS_STD: [f64; 2] = [1.0, 0.03];
const BIAS_TIME_CONSTANT_S: f64 = 20.0;

/// Stance duration and swing duration at a walking speed, in s (faster trots step quicker).
pub fn gait_timing(speed_m_per_s: f64) -> (f64, f64) {
    let stance = (0.55 - 0.35 * (speed_m_per_s - 0.25)).max(0.25);
    let swing = (0.35 - 0.1 * (speed_m_per_s - 0.25)).max(0.25);
    (stance, swing)
}

/// What the foot's physics does at a sample, noise-free and in the contact frame: what the tests
/// check the model against.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactPhysics {
    /// Normal force, in N (0 in swing).
    pub normal_n: f64,
    /// Shear force along the contact plane, in N.
    pub shear_n: [f64; 2],
    /// The static friction coefficient in force on this step.
    pub static_friction: f64,
    /// Whether the foot slid at any time during the sample interval.
    pub slipping: bool,
}

/// Everything drawn once per step.
#[derive(Debug, Clone, Copy)]
struct StepPlan {
    terrain: Terrain,
    walk: u32,
    contact: ContactParameters,
    stiffness: f64,
    stance_s: f64,
    /// Mean load of the leg over the stance, in N.
    load_n: f64,
    touchdown_speed: f64,
    shank_touchdown_rad: f64,
    shank_liftoff_rad: f64,
    shank_roll_rad: f64,
    tilt_rad: [f64; 2],
    brake_ratio: f64,
    lateral_ratio: f64,
    slope_ratio: f64,
    static_friction: f64,
    kinetic_friction: f64,
    /// Stance phase `s` at which the support settles, if it does on this step.
    settle_at: Option<f64>,
    centre_of_pressure: [f64; 2],
    twist_m: f64,
    leg_mass: f64,
    /// How far the foot travels in the swing after this stance, in m.
    step_length_m: f64,
}

#[derive(Debug, Clone, Copy)]
struct Stance {
    plan: StepPlan,
    contact_id: u32,
    touchdown_tick: u64,
    elapsed_s: f64,
    depth: f64,
    velocity: f64,
    plastic_depth: f64,
    deepest: f64,
    shear: [f64; 2],
    slipping: bool,
    settled: bool,
}

#[derive(Debug, Clone, Copy)]
struct Swing {
    liftoff_s: f64,
    shank_start_rad: f64,
    step_length_m: f64,
}

#[derive(Debug, Clone, Copy)]
enum Phase {
    Swing(Swing),
    Stance(Stance),
}

/// A finished contact, as ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ContactRecord {
    pub foot: usize,
    /// Contact index within this foot's stream.
    pub contact: u32,
    pub walk: u32,
    pub terrain: Terrain,
    /// First tick whose sample lies in stance.
    pub onset_tick: u64,
    /// First tick after the stance (the foot is in the air).
    pub end_tick: u64,
}

/// One foot's reading at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootReading {
    /// Fx, Fy, Fz in N and Tx, Ty, Tz in N·m, in the sensor (shank) frame.
    pub values: [f32; CHANNELS],
    pub truth: GroundTruth,
    /// The walk of the current step (in stance) or of the robot (in swing).
    pub walk: u32,
    pub physics: ContactPhysics,
    /// Set on the tick at which a contact ended.
    pub ended: Option<ContactRecord>,
}

/// Where a foot is in the campaign's schedule of touchdowns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Schedule {
    /// The next touchdown, in s, on this walk.
    Touchdown { at_s: f64, walk: WalkPlan },
    /// No more steps: the campaign is over for this foot.
    Done,
}

/// One foot of the robot and its sensor.
#[derive(Debug, Clone)]
pub struct FootSimulator {
    foot: usize,
    noise: Noise,
    robot_mass_kg: f64,
    sample_period_s: f64,
    substeps: usize,
    phase: Phase,
    next: Schedule,
    last_touchdown_s: f64,
    contacts: u32,
    bias: [f64; CHANNELS],
    texture_state: f64,
}

impl FootSimulator {
    pub fn new(foot: usize, seed: u64, robot_mass_kg: f64, sample_rate_hz: f64) -> Self {
        // Stream 0 is the walk plan's; feet take 1..=4.
        let mut noise = Noise::new(seed, 1 + foot as u64);
        let bias = core::array::from_fn(|c| noise.normal() * BIAS_STD[c / 3]);
        Self {
            foot,
            noise,
            robot_mass_kg,
            sample_period_s: 1.0 / sample_rate_hz,
            substeps: (INTEGRATION_RATE_HZ / sample_rate_hz).round().max(1.0) as usize,
            phase: Phase::Swing(Swing {
                liftoff_s: 0.0,
                shank_start_rad: SHANK_LIFTOFF_DEG.to_radians(),
                step_length_m: 0.0,
            }),
            next: Schedule::Done,
            last_touchdown_s: f64::NEG_INFINITY,
            contacts: 0,
            bias,
            texture_state: 0.0,
        }
    }

    /// The pending touchdown, for the scheduler.
    pub fn schedule(&self) -> Schedule {
        self.next
    }

    pub fn set_schedule(&mut self, next: Schedule) {
        self.next = next;
    }

    /// When the last stance began, in s.
    pub fn last_touchdown_s(&self) -> f64 {
        self.last_touchdown_s
    }

    pub fn in_stance(&self) -> bool {
        matches!(self.phase, Phase::Stance(_))
    }

    /// A small random offset of a touchdown time, in s, from this foot's own noise.
    pub fn jitter(&mut self, relative: f64) -> f64 {
        self.noise.normal() * relative
    }

    /// Simulates the sample interval that ends at tick `tick` (time `tick / rate`) while the
    /// robot is on `robot_walk`.
    pub fn sample(&mut self, tick: u64, robot_walk: &WalkPlan) -> FootReading {
        let dt = self.sample_period_s / self.substeps as f64;
        let start_s = (tick as f64 - 1.0) * self.sample_period_s;
        let mut mean = Accumulated::default();
        let mut ended = None;
        for j in 0..self.substeps {
            let now_s = start_s + (j + 1) as f64 * dt;
            if let (Phase::Swing(_), Schedule::Touchdown { at_s, walk }) = (self.phase, self.next)
                && now_s >= at_s
            {
                self.touch_down(tick, at_s, &walk);
            }
            match &mut self.phase {
                Phase::Stance(stance) => {
                    let lifted = stance.step(dt, &mut mean);
                    if lifted {
                        ended = Some(ContactRecord {
                            foot: self.foot,
                            contact: stance.contact_id,
                            walk: stance.plan.walk,
                            terrain: stance.plan.terrain,
                            onset_tick: stance.touchdown_tick,
                            end_tick: tick + u64::from(j + 1 < self.substeps),
                        });
                        self.phase = Phase::Swing(Swing {
                            liftoff_s: now_s,
                            shank_start_rad: stance.plan.shank_liftoff_rad,
                            step_length_m: stance.plan.step_length_m,
                        });
                    }
                }
                Phase::Swing(swing) => mean.add_swing(swing_acceleration(swing, now_s, self.next)),
            }
        }
        mean.scale(1.0 / self.substeps as f64);
        self.sense(tick, &mean, robot_walk, ended)
    }

    fn touch_down(&mut self, tick: u64, at_s: f64, walk: &WalkPlan) {
        let plan = self.draw_step(walk);
        self.last_touchdown_s = at_s;
        self.phase = Phase::Stance(Stance {
            plan,
            contact_id: self.contacts,
            touchdown_tick: tick,
            elapsed_s: 0.0,
            depth: 0.0,
            velocity: plan.touchdown_speed,
            plastic_depth: 0.0,
            deepest: 0.0,
            shear: [0.0; 2],
            slipping: false,
            settled: false,
        });
        self.contacts += 1;
        self.next = Schedule::Done;
    }

    fn draw_step(&mut self, walk: &WalkPlan) -> StepPlan {
        let n = &mut self.noise;
        // The walk's terrain condition, and the local heterogeneity under this one step.
        let mut contact = walk.terrain.contact();
        contact.reference_sinkage_m *= walk.softness_scale * libm::exp(0.1 * n.normal());
        contact.damping_s_per_m *= walk.damping_scale * libm::exp(0.1 * n.normal());
        let (stance_s, swing_s) = gait_timing(walk.speed_m_per_s);
        let weight_n = (self.robot_mass_kg + walk.payload_kg) * GRAVITY;
        let leg_mass = 0.1 * self.robot_mass_kg;
        let lateral_side = if self.foot.is_multiple_of(2) { 1.0 } else { -1.0 };
        let settles = n.chance(contact.settle_probability);
        StepPlan {
            terrain: walk.terrain,
            walk: walk.id,
            contact,
            stiffness: contact.stiffness(),
            stance_s: stance_s * (1.0 + 0.06 * n.normal()).clamp(0.8, 1.2),
            load_n: (weight_n / 2.0 - leg_mass * GRAVITY) * (1.0 + 0.08 * n.normal()).clamp(0.75, 1.25),
            touchdown_speed: (walk.touchdown_speed_m_per_s * (1.0 + 0.2 * n.normal())).max(0.05),
            shank_touchdown_rad: (SHANK_TOUCHDOWN_DEG + 4.0 * n.normal()).to_radians(),
            shank_liftoff_rad: (SHANK_LIFTOFF_DEG + 4.0 * n.normal()).to_radians(),
            shank_roll_rad: (3.0 * n.normal()).to_radians(),
            tilt_rad: [
                n.normal() * contact.roughness_rad,
                n.normal() * contact.roughness_rad,
            ],
            brake_ratio: (0.15 + 0.3 * (walk.speed_m_per_s - 0.25)).max(0.05) * (1.0 + 0.15 * n.normal()),
            lateral_ratio: lateral_side * 0.06 * (1.0 + 0.3 * n.normal()),
            slope_ratio: libm::tan(walk.slope_rad),
            static_friction: contact.static_friction * walk.friction_scale,
            kinetic_friction: contact.kinetic_friction * walk.friction_scale,
            settle_at: settles.then(|| n.uniform(0.2, 0.8)),
            centre_of_pressure: [0.2 * n.normal(), 0.3 * n.normal()],
            twist_m: 0.003 * n.normal(),
            leg_mass,
            step_length_m: walk.speed_m_per_s * (stance_s + swing_s),
        }
    }

    /// Turns the interval's mean physics into the sensor's reading.
    fn sense(
        &mut self,
        tick: u64,
        mean: &Accumulated,
        robot_walk: &WalkPlan,
        ended: Option<ContactRecord>,
    ) -> FootReading {
        let (force_g, torque_s, shank, physics, truth, walk) = match &self.phase {
            Phase::Stance(stance) => {
                let p = &stance.plan;
                // Texture: a ripple of the contact force, low-passed so it is not white.
                self.texture_state = 0.7 * self.texture_state + 0.3 * self.noise.normal();
                let ripple = 1.0 + p.contact.texture * self.texture_state;
                let local = [
                    mean.shear[0] * ripple,
                    mean.shear[1] * ripple,
                    mean.normal * ripple,
                ];
                let s = (stance.elapsed_s / p.stance_s).min(1.0);
                let shank = p.shank_touchdown_rad + (p.shank_liftoff_rad - p.shank_touchdown_rad) * s;
                let force_g = tilt(p.tilt_rad, local);
                let torque = contact_torque(p, mean.depth, s, local[2], force_g, shank);
                let physics = ContactPhysics {
                    normal_n: mean.normal,
                    shear_n: mean.shear,
                    static_friction: p.static_friction,
                    slipping: mean.slipping,
                };
                (
                    force_g,
                    torque,
                    (shank, p.shank_roll_rad),
                    physics,
                    GroundTruth::stance(p.terrain.index(), stance.contact_id),
                    p.walk,
                )
            }
            Phase::Swing(swing) => {
                let force_g = mean.swing_acceleration.map(|a| -FOOT_MASS_KG * a);
                let shank = swing_shank(swing, (tick as f64) * self.sample_period_s, self.next);
                let physics = ContactPhysics::default();
                (
                    force_g,
                    [0.0; 3],
                    (shank, 0.0),
                    physics,
                    GroundTruth::swing(robot_walk.terrain.index()),
                    robot_walk.id,
                )
            }
        };
        let force_s = to_sensor(shank, force_g);
        let mut values = [0f32; CHANNELS];
        let decay = self.sample_period_s / BIAS_TIME_CONSTANT_S;
        for c in 0..CHANNELS {
            let kind = c / 3;
            let clean = if kind == 0 { force_s[c] } else { torque_s[c - 3] };
            self.bias[c] +=
                -self.bias[c] * decay + BIAS_STD[kind] * libm::sqrt(2.0 * decay) * self.noise.normal();
            values[c] = (clean + self.bias[c] + NOISE_STD[kind] * self.noise.normal()) as f32;
        }
        FootReading {
            values,
            truth,
            walk,
            physics,
            ended,
        }
    }
}

impl Stance {
    /// Advances the contact dynamics by `dt`; returns `true` when the foot has left the ground.
    fn step(&mut self, dt: f64, mean: &mut Accumulated) -> bool {
        let p = self.plan;
        let s = self.elapsed_s / p.stance_s;
        let unloading = s >= 1.0;
        let leg_force = if unloading {
            -LIFT_FORCE_N
        } else {
            p.load_n * libm::sqrt(libm::sin(PI * s)) / BUMP_MEAN
        };
        if let Some(at) = p.settle_at
            && !self.settled
            && s >= at
        {
            self.plastic_depth += p.contact.settle_depth_m;
            self.settled = true;
        }
        let normal = self.normal_force(&p);
        let acceleration = (leg_force + p.leg_mass * GRAVITY - normal) / p.leg_mass;
        self.velocity += acceleration * dt;
        self.depth += self.velocity * dt;
        self.deepest = self.deepest.max(self.depth);
        self.plastic_depth = self.plastic_depth.max(p.contact.plasticity * self.deepest);
        self.elapsed_s += dt;

        let normal = self.normal_force(&p);
        self.update_shear(&p, s, normal, dt);
        mean.add_stance(normal, self.shear, self.depth - self.plastic_depth, self.slipping);
        let airborne = self.depth <= self.plastic_depth && self.velocity < 0.0;
        // The leg always leaves the ground well before three stance times; the bound only keeps
        // a pathological parameter set from holding the foot down forever.
        (unloading && airborne) || s > 3.0
    }

    fn normal_force(&self, p: &StepPlan) -> f64 {
        let indentation = self.depth - self.plastic_depth;
        if indentation <= 0.0 {
            return 0.0;
        }
        let elastic = p.stiffness * libm::pow(indentation, p.contact.exponent);
        (elastic * (1.0 + p.contact.damping_s_per_m * self.velocity)).max(0.0)
    }

    fn update_shear(&mut self, p: &StepPlan, s: f64, normal: f64, dt: f64) {
        let s = s.min(1.0);
        let demand = [
            normal * (-p.brake_ratio * libm::cos(PI * s) + p.slope_ratio),
            normal * p.lateral_ratio * libm::sin(PI * s),
        ];
        let demand_size = libm::hypot(demand[0], demand[1]);
        if self.slipping && demand_size < p.kinetic_friction * normal {
            self.slipping = false;
        }
        if !self.slipping {
            let follow = (dt / p.contact.shear_lag_s).min(1.0);
            for (shear, want) in self.shear.iter_mut().zip(demand) {
                *shear += (want - *shear) * follow;
            }
            if libm::hypot(self.shear[0], self.shear[1]) > p.static_friction * normal {
                self.slipping = true;
            }
        }
        if self.slipping {
            // Sliding: kinetic friction along the demand, modulated by the stick-slip cycle
            // (a sawtooth: the force builds up while the rubber sticks, then releases).
            let cycle = (self.elapsed_s * p.contact.stick_slip_hz).fract();
            let size = p.kinetic_friction * normal * (1.0 + 0.25 * (cycle - 0.5));
            let direction = if demand_size > 0.0 {
                [demand[0] / demand_size, demand[1] / demand_size]
            } else {
                [0.0, 0.0]
            };
            self.shear = direction.map(|d| d * size);
        }
    }
}

/// Means over one sample interval.
#[derive(Debug, Default)]
struct Accumulated {
    normal: f64,
    shear: [f64; 2],
    depth: f64,
    slipping: bool,
    swing_acceleration: [f64; 3],
}

impl Accumulated {
    fn add_stance(&mut self, normal: f64, shear: [f64; 2], depth: f64, slipping: bool) {
        self.normal += normal;
        self.shear[0] += shear[0];
        self.shear[1] += shear[1];
        self.depth += depth.max(0.0);
        self.slipping |= slipping;
    }

    fn add_swing(&mut self, acceleration: [f64; 3]) {
        for (sum, a) in self.swing_acceleration.iter_mut().zip(acceleration) {
            *sum += a;
        }
    }

    fn scale(&mut self, factor: f64) {
        self.normal *= factor;
        self.shear = self.shear.map(|v| v * factor);
        self.depth *= factor;
        self.swing_acceleration = self.swing_acceleration.map(|v| v * factor);
    }
}

/// Progress through the swing, 0 at lift-off, 1 at the next touchdown; `None` with no next step.
fn swing_progress(swing: &Swing, now_s: f64, next: Schedule) -> Option<(f64, f64)> {
    match next {
        Schedule::Touchdown { at_s, .. } if at_s > swing.liftoff_s => {
            let duration = at_s - swing.liftoff_s;
            Some((((now_s - swing.liftoff_s) / duration).clamp(0.0, 1.0), duration))
        }
        _ => None,
    }
}

/// Acceleration of the foot on a cycloid trajectory (forward) with a sin^2 lift (up), in the
/// ground frame.
fn swing_acceleration(swing: &Swing, now_s: f64, next: Schedule) -> [f64; 3] {
    let Some((u, duration)) = swing_progress(swing, now_s, next) else {
        return [0.0; 3];
    };
    let w = 2.0 * PI / duration;
    let forward = swing.step_length_m * w / duration * libm::sin(w * u * duration);
    let up = SWING_HEIGHT_M * 0.5 * w * w * libm::cos(w * u * duration);
    [forward, 0.0, up]
}

/// The shank swings back from its lift-off pitch to the touchdown pitch.
fn swing_shank(swing: &Swing, now_s: f64, next: Schedule) -> f64 {
    let touchdown = SHANK_TOUCHDOWN_DEG.to_radians();
    match swing_progress(swing, now_s, next) {
        Some((u, _)) => swing.shank_start_rad + (touchdown - swing.shank_start_rad) * u,
        None => swing.shank_start_rad,
    }
}

/// Rotation about x by `angle` (right-handed).
fn rotate_x(angle: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = (libm::sin(angle), libm::cos(angle));
    [v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]]
}

/// Rotation about y by `angle` (right-handed).
fn rotate_y(angle: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = (libm::sin(angle), libm::cos(angle));
    [c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// From the tilted local contact frame to the ground frame.
fn tilt(tilt_rad: [f64; 2], local: [f64; 3]) -> [f64; 3] {
    rotate_y(tilt_rad[1], rotate_x(tilt_rad[0], local))
}

/// From the ground frame to the sensor frame of a shank pitched by `shank.0` and rolled by
/// `shank.1`.
fn to_sensor(shank: (f64, f64), ground: [f64; 3]) -> [f64; 3] {
    rotate_x(-shank.1, rotate_y(-shank.0, ground))
}

/// Torque about the sensor origin, in the sensor frame.
fn contact_torque(p: &StepPlan, depth: f64, s: f64, normal: f64, force_g: [f64; 3], shank: f64) -> [f64; 3] {
    let shank = (shank, p.shank_roll_rad);
    // Contact patch of a sphere pressed `depth` deep, no wider than the foot.
    let patch = libm::sqrt(2.0 * FOOT_RADIUS_M * depth).min(FOOT_RADIUS_M);
    // The centre of pressure rolls from the back to the front of the patch over the stance.
    let cop = [
        (0.6 * (s - 0.5) + p.centre_of_pressure[0]).clamp(-1.0, 1.0) * patch,
        p.centre_of_pressure[1].clamp(-1.0, 1.0) * patch,
    ];
    let normal_g = tilt(p.tilt_rad, [0.0, 0.0, 1.0]);
    let offset_g = tilt(p.tilt_rad, [cop[0], cop[1], -FOOT_RADIUS_M]);
    let lever = to_sensor(shank, offset_g);
    let lever = [lever[0], lever[1], lever[2] - SENSOR_TO_BALL_M];
    let moment = cross(lever, to_sensor(shank, force_g));
    // Twisting friction of the patch about the normal, bounded by what friction can hold.
    let twist_limit = 2.0 / 3.0 * p.static_friction * normal * patch;
    let twist = (p.twist_m * normal).clamp(-twist_limit, twist_limit);
    let twist_s = to_sensor(shank, normal_g.map(|n| n * twist));
    [
        moment[0] + twist_s[0],
        moment[1] + twist_s[1],
        moment[2] + twist_s[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_preserve_length_and_invert() {
        let v = [1.0, -2.0, 3.0];
        let r = to_sensor((0.7, -0.2), tilt([0.1, 0.3], v));
        let len = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        assert!((len(r) - len(v)).abs() < 1e-12);
        let back = rotate_y(0.4, rotate_y(-0.4, v));
        assert!(back.iter().zip(v).all(|(a, b)| (a - b).abs() < 1e-12));
    }

    #[test]
    fn shank_pitch_mixes_normal_force_into_fx_and_fz() {
        // A pure normal force seen from a shank pitched 60 degrees: half of it on the axis.
        let f = to_sensor((60f64.to_radians(), 0.0), [0.0, 0.0, 100.0]);
        assert!((f[2] - 50.0).abs() < 1e-9);
        assert!((f[0] + 100.0 * 60f64.to_radians().sin()).abs() < 1e-9);
    }

    #[test]
    fn gait_is_slower_at_low_speed() {
        let (slow_stance, slow_swing) = gait_timing(0.25);
        let (fast_stance, _) = gait_timing(0.75);
        assert!((slow_stance - 0.55).abs() < 1e-12 && (slow_swing - 0.35).abs() < 1e-12);
        assert!(fast_stance < slow_stance);
        assert_eq!(gait_timing(5.0), (0.25, 0.25));
    }
}

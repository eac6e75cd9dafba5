//! Synthetic drivers and worlds with known answers, for tests, benchmarks and demos.
//!
//! [`SyntheticModel`] stands in for the snapshot model: each side's task difficulty TD(t) and
//! steering gain K_s(t) are closed-form functions of time (time read from the ego's x at a
//! known constant speed), and the driver law applied on top is the paper's: eq. 48 per
//! object, the per-side combination of eq. 45, the rate cap of eq. 49 and the road-wheel
//! limit. A log generated with a known driver therefore has known K_sen, TD_min and δ̇_max.

use super::{ClosedLoopReplay, Environment, FitError, Log, LogSample, SnapshotModel};
use crate::model::snapshot::{Evaluation, ObjectEvaluation, ObstacleState, RoadEdge, Snapshot};
use crate::model::types::{
    BicycleParameters, DriverParameters, ObjectKind, RoadEdgeMethod, SEDAN_LENGTH, SEDAN_WIDTH,
    Side, Vec2,
};

/// A straight road along x with edges at y = ±half_width and no obstacles.
#[derive(Debug, Clone)]
pub struct StraightRoad {
    edges: Vec<RoadEdge>,
    sample_time: f64,
}

impl StraightRoad {
    /// Edges at y = ±`half_width` (m) from x = −100 m to `length` (m); driver step
    /// `sample_time` (s).
    pub fn new(half_width: f64, length: f64, sample_time: f64) -> Self {
        let edge = |id: &str, y: f64, side| RoadEdge {
            id: id.to_owned(),
            points: vec![Vec2::new(-100.0, y), Vec2::new(length, y)],
            side: Some(side),
        };
        Self {
            edges: vec![
                edge("left", half_width, Side::Left),
                edge("right", -half_width, Side::Right),
            ],
            sample_time,
        }
    }
}

impl Environment for StraightRoad {
    fn sample_time(&self) -> f64 {
        self.sample_time
    }
    fn road_edges(&self) -> &[RoadEdge] {
        &self.edges
    }
    fn obstacles_at(&self, _t: f64, out: &mut Vec<ObstacleState>) {
        out.clear();
    }
    fn ego_footprint(&self) -> (f64, f64) {
        (SEDAN_LENGTH, SEDAN_WIDTH)
    }
    fn bicycle_parameters(&self) -> BicycleParameters {
        BicycleParameters::sedan()
    }
    fn road_edge_method(&self) -> RoadEdgeMethod {
        RoadEdgeMethod::Perpendicular
    }
}

/// The 90° turn of the paper's experiment (§4.3): an 8 m wide road, a straight along x to
/// x = `straight` (200 m in the paper), then a left turn with inner (left) edge radius 30 m and
/// outer (right) edge radius 38 m about (straight, 34), then a straight along y. The ego
/// starts on the centreline y = 0. Edges are polylines with a point every degree of the arc.
#[derive(Debug, Clone)]
pub struct TurnRoad {
    edges: Vec<RoadEdge>,
    sample_time: f64,
}

impl TurnRoad {
    /// Inner radius of the paper's turn, m.
    pub const INNER_RADIUS: f64 = 30.0;
    /// Outer radius of the paper's turn, m.
    pub const OUTER_RADIUS: f64 = 38.0;

    /// The turn after `straight` metres, with driver step `sample_time` (s).
    pub fn new(straight: f64, sample_time: f64) -> Self {
        let centre_radius = 0.5 * (Self::INNER_RADIUS + Self::OUTER_RADIUS);
        let centre = Vec2::new(straight, centre_radius);
        let edge = |id: &str, radius: f64, side| {
            let mut points = vec![Vec2::new(-100.0, centre.y - radius)];
            // From −90° (below the centre) to 0° (to its right), counter-clockwise.
            for deg in 0..=90 {
                let a = (deg as f64 - 90.0).to_radians();
                points.push(centre + radius * Vec2::new(a.cos(), a.sin()));
            }
            points.push(Vec2::new(centre.x + radius, centre.y + 200.0));
            RoadEdge {
                id: id.to_owned(),
                points,
                side: Some(side),
            }
        };
        Self {
            edges: vec![
                edge("inner", Self::INNER_RADIUS, Side::Left),
                edge("outer", Self::OUTER_RADIUS, Side::Right),
            ],
            sample_time,
        }
    }
}

impl Environment for TurnRoad {
    fn sample_time(&self) -> f64 {
        self.sample_time
    }
    fn road_edges(&self) -> &[RoadEdge] {
        &self.edges
    }
    fn obstacles_at(&self, _t: f64, out: &mut Vec<ObstacleState>) {
        out.clear();
    }
    fn ego_footprint(&self) -> (f64, f64) {
        (SEDAN_LENGTH, SEDAN_WIDTH)
    }
    fn bicycle_parameters(&self) -> BicycleParameters {
        BicycleParameters::sedan()
    }
    fn road_edge_method(&self) -> RoadEdgeMethod {
        RoadEdgeMethod::Perpendicular
    }
}

/// One side's difficulty and gain over time: TD(t) = base + peak·exp(−((t − centre)/width)²),
/// K_s(t) = gain·(1 + gain_variation·sin(t)). `gain` is the magnitude; the sign follows the
/// side (right > 0, left < 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideProfile {
    /// TD far from the bump, 1/s.
    pub base: f64,
    /// Height of the bump, 1/s.
    pub peak: f64,
    /// Time of the bump's top, s.
    pub centre: f64,
    /// Width of the bump, s.
    pub width: f64,
    /// |K_s| on average, rad·s.
    pub gain: f64,
    /// Relative variation of K_s (so that K_s·TD and K_s are not collinear).
    pub gain_variation: f64,
}

impl SideProfile {
    /// TD at time t, 1/s.
    pub fn difficulty(&self, t: f64) -> f64 {
        let z = (t - self.centre) / self.width;
        (self.base + self.peak * (-z * z).exp()).max(0.0)
    }
    /// |K_s| at time t, rad·s.
    pub fn gain_magnitude(&self, t: f64) -> f64 {
        self.gain * (1.0 + self.gain_variation * t.sin())
    }
}

/// A snapshot model with exogenous difficulty and gain series (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticModel {
    /// The ego's constant speed along x, m/s; time is x / speed.
    pub speed: f64,
    /// The right-side object (a right road edge), if any.
    pub right: Option<SideProfile>,
    /// The left-side object, if any.
    pub left: Option<SideProfile>,
}

impl SnapshotModel for SyntheticModel {
    fn evaluate(&self, s: &Snapshot) -> Evaluation {
        let t = s.ego.position.x / self.speed;
        let d = &s.driver;
        let mut objects = Vec::new();
        let mut right_change = 0.0f64;
        let mut left_change = 0.0f64;
        for (side, profile, sign) in [
            (Side::Right, self.right, 1.0),
            (Side::Left, self.left, -1.0),
        ] {
            let Some(p) = profile else { continue };
            let td = p.difficulty(t);
            let gain = sign * p.gain_magnitude(t);
            // Eq. 48, per object.
            let change = d.sensitivity_gain * gain * (td - d.min_difficulty);
            match side {
                Side::Right => right_change = right_change.max(change),
                Side::Left => left_change = left_change.min(change),
            }
            objects.push(ObjectEvaluation {
                id: format!("{side:?}").to_lowercase(),
                kind: ObjectKind::RoadEdge,
                side,
                demand: td,
                capability: 0.0,
                task_difficulty: td,
                ttc: None,
                tta: None,
                gain: Some(gain),
                steering_change: change,
                collision_point: None,
                distance: 1.0,
                closing_speed: 0.0,
                edge_candidate: None,
            });
        }
        // Eq. 45 (per side), then eq. 49's cap, then the wheel limit (eq. 46).
        let mut change = right_change.max(0.0) + left_change.min(0.0);
        if let Some(rate) = d.max_steering_wheel_rate {
            let cap = rate * s.sample_time / s.ego.vehicle.steering_ratio;
            change = change.clamp(-cap, cap);
        }
        let limit = s.ego.vehicle.max_road_wheel_angle;
        Evaluation {
            steering_change: change,
            steering_angle: (s.ego.steering_angle + change).clamp(-limit, limit),
            most_demanding_left: self.left.map(|_| "left".to_owned()),
            most_demanding_right: self.right.map(|_| "right".to_owned()),
            objects,
        }
    }
}

/// A deterministic normal generator (SplitMix64 and Box–Muller), so tests need no crate.
#[derive(Debug, Clone)]
pub struct Gaussian {
    state: u64,
}

impl Gaussian {
    /// A generator with the given seed.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }
    /// One uniform draw in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    /// One standard normal draw.
    pub fn sample(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The driver's steering-wheel angles, rad, at its own steps t_k = k·T_s, k = 0..=steps, from
/// δ₀ = 0, on a straight run at the model's speed.
pub fn driver_series(
    model: &SyntheticModel,
    env: &dyn Environment,
    driver: &DriverParameters,
    steps: usize,
) -> Vec<f64> {
    let ts = env.sample_time();
    let ratio = env.bicycle_parameters().steering_ratio;
    let mut delta = 0.0;
    let mut out = Vec::with_capacity(steps + 1);
    out.push(0.0);
    let mut obstacles = Vec::new();
    for k in 0..steps {
        let t = k as f64 * ts;
        let row = straight_sample(model.speed, t, delta * ratio);
        let log = Log::from_samples([row]).expect("a straight-run row is finite");
        env.obstacles_at(t, &mut obstacles);
        let snap = super::snapshot_at(&log, 0, env, delta, *driver, obstacles.clone());
        delta = model.evaluate(&snap).steering_angle;
        out.push(delta * ratio);
    }
    out
}

fn straight_sample(speed: f64, t: f64, steering_wheel_angle: f64) -> LogSample {
    LogSample {
        t,
        x: speed * t,
        y: 0.0,
        yaw: 0.0,
        vx: speed,
        vy: 0.0,
        yaw_rate: 0.0,
        steering_wheel_angle,
    }
}

/// A log of the synthetic driver: `steps` driver steps, recorded `oversample` times per step
/// (the steering wheel moving linearly within a step), with Gaussian noise of
/// `noise_deg` degrees on the steering-wheel angle.
pub fn generate_log(
    model: &SyntheticModel,
    env: &dyn Environment,
    driver: &DriverParameters,
    steps: usize,
    oversample: usize,
    noise_deg: f64,
    seed: u64,
) -> Log {
    let ts = env.sample_time();
    let series = driver_series(model, env, driver, steps);
    let m = oversample.max(1);
    let mut rng = Gaussian::new(seed);
    let rows = (0..=steps * m).map(|j| {
        let (k, f) = (j / m, (j % m) as f64 / m as f64);
        let swa = if k >= steps {
            series[steps]
        } else {
            series[k] + f * (series[k + 1] - series[k])
        };
        let noise = noise_deg.to_radians() * rng.sample();
        straight_sample(model.speed, j as f64 * ts / m as f64, swa + noise)
    });
    Log::from_samples(rows.collect::<Vec<_>>()).expect("generated rows are finite and increasing")
}

/// A closed-loop replay of the synthetic world (its difficulty does not depend on the
/// steering, so closed and open loop coincide): for checking the plumbing.
pub struct SyntheticReplay<'a> {
    /// The synthetic model.
    pub model: &'a SyntheticModel,
    /// The environment.
    pub env: &'a dyn Environment,
}

impl ClosedLoopReplay for SyntheticReplay<'_> {
    fn replay(
        &self,
        driver: &DriverParameters,
        initial: &LogSample,
        times: &[f64],
    ) -> Result<Vec<f64>, FitError> {
        let ts = self.env.sample_time();
        let ratio = self.env.bicycle_parameters().steering_ratio;
        let mut delta = initial.steering_wheel_angle / ratio;
        let mut out = Vec::with_capacity(times.len());
        let mut t_driver = initial.t;
        let mut obstacles = Vec::new();
        for &t in times {
            while t_driver + 0.5 * ts < t {
                let row = straight_sample(self.model.speed, t_driver, delta * ratio);
                let log = Log::from_samples([row]).map_err(|e| FitError::Replay(e.to_string()))?;
                self.env.obstacles_at(t_driver, &mut obstacles);
                let snap = super::snapshot_at(&log, 0, self.env, delta, *driver, obstacles.clone());
                delta = self.model.evaluate(&snap).steering_angle;
                t_driver += ts;
            }
            out.push(delta * ratio);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turn_geometry_matches_section_4_3() {
        let road = TurnRoad::new(200.0, 1.0 / 24.0);
        let [inner, outer] = road.road_edges() else {
            panic!("two edges")
        };
        assert_eq!(
            (inner.side, outer.side),
            (Some(Side::Left), Some(Side::Right))
        );
        let centre = Vec2::new(200.0, 34.0);
        for (edge, radius) in [(inner, 30.0), (outer, 38.0)] {
            // Arc points (all but the two straight ends) sit on their radius.
            for p in &edge.points[1..edge.points.len() - 1] {
                assert!(((p - centre).norm() - radius).abs() < 1e-9);
            }
        }
        // The straight is 8 m wide and centred on y = 0; the exit straight too, about x = 234.
        assert!((inner.points[0].y - 4.0).abs() < 1e-12 && (outer.points[0].y + 4.0).abs() < 1e-12);
        let (a, b) = (
            inner.points.last().expect("end"),
            outer.points.last().expect("end"),
        );
        assert!((a.x - 230.0).abs() < 1e-12 && (b.x - 238.0).abs() < 1e-12);
    }

    #[test]
    fn synthetic_model_mirrors() {
        // Swapping sides flips the steering change (the mirror symmetry y → −y).
        let p = SideProfile {
            base: 0.0,
            peak: 1.0,
            centre: 1.0,
            width: 1.0,
            gain: 0.01,
            gain_variation: 0.0,
        };
        let a = SyntheticModel {
            speed: 10.0,
            right: Some(p),
            left: None,
        };
        let b = SyntheticModel {
            speed: 10.0,
            right: None,
            left: Some(p),
        };
        let env = StraightRoad::new(4.0, 100.0, 0.1);
        let driver = DriverParameters::ideal();
        let sa = driver_series(&a, &env, &driver, 20);
        let sb = driver_series(&b, &env, &driver, 20);
        assert!(sa[20] > 0.0);
        for (x, y) in sa.iter().zip(&sb) {
            assert!((x + y).abs() < 1e-15);
        }
    }
}

//! A resolved scenario as the fitting's [`Environment`] (what the driver of a log faced) and
//! [`ClosedLoopReplay`] (the fitted driver driving the scenario's plant from the log's
//! initial state), so that a trace exported by a run is a log that fits as it is.
//!
//! # The replay's clock
//! The log's clock is the scenario's: obstacles are where their trajectories put them at the
//! log's time `t`. A replay from a log whose first sample is at t₀ ≠ 0 runs the scenario with
//! every trajectory shifted by t₀ (evaluated at τ + t₀ for simulated time τ), the ego placed
//! at the first sample's position and heading with its speed along the heading; its lateral
//! velocity and yaw rate start at zero (the plants start in straight running) and its
//! steering at zero, like every scenario run. A trace exported by a run starts in exactly
//! that state, so simulate → fit → replay round-trips.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::simulate::{build_plant, run_keeping};
use super::spec::{ResolvedScenario, ScenarioError};
use super::trajectory::Trajectory;
use crate::model::fitting::prepare::{self, typical_step, window_rows_before};
use crate::model::fitting::{
    self, AccelerationSource, ClosedLoopReplay, Environment, FitError, FitOptions, FitResult, Log,
    LogSample, PaperModel, SteeringTiming, TimingChoice,
};
use crate::model::snapshot::{ObstacleState, RoadEdge};
use crate::model::types::{BicycleParameters, DriverParameters, RoadEdgeMethod, Vec2};

/// A resolved scenario seen by the fitting: road edges, obstacles over time, the plant's
/// footprint and bicycle parameters, and closed-loop replays on the scenario's plant.
#[derive(Debug, Clone)]
pub struct ScenarioEnvironment {
    scenario: ResolvedScenario,
    edges: Vec<RoadEdge>,
    footprint: (f64, f64),
    bicycle: BicycleParameters,
}

impl ScenarioEnvironment {
    /// The environment of `scenario` (its plant is built once for the footprint and the
    /// bicycle parameters).
    pub fn new(scenario: ResolvedScenario) -> Result<Self, ScenarioError> {
        let plant = build_plant(&scenario)?;
        let edges = scenario.road_edges.iter().map(RoadEdge::from).collect();
        Ok(Self {
            footprint: plant.footprint(),
            bicycle: plant.bicycle_parameters(),
            scenario,
            edges,
        })
    }

    /// The scenario.
    pub fn scenario(&self) -> &ResolvedScenario {
        &self.scenario
    }

    /// The scenario a replay of `driver` from `initial` for `duration` seconds runs (see the
    /// module documentation for the clock and the initial state).
    pub fn replay_scenario(
        &self,
        driver: &DriverParameters,
        initial: &LogSample,
        duration: f64,
    ) -> ResolvedScenario {
        let mut s = self.scenario.clone();
        let (sin, cos) = initial.yaw.sin_cos();
        let forward = cos * initial.vx + sin * initial.vy;
        s.ego.position = Vec2::new(initial.x, initial.y);
        s.ego.yaw = initial.yaw;
        s.ego.speed_kmh = forward * 3.6;
        s.driver = *driver;
        s.open_loop_steering = None;
        s.trace_step = None;
        s.duration = duration;
        for o in &mut s.obstacles {
            o.trajectory = shifted(&o.trajectory, initial.t);
        }
        s
    }
}

/// `trajectory` with its clock advanced by `t0`: the result at τ is the original at τ + t0.
pub fn shifted(trajectory: &Trajectory, t0: f64) -> Trajectory {
    match trajectory.clone() {
        Trajectory::ConstantVelocity {
            position,
            velocity,
            yaw,
        } => Trajectory::ConstantVelocity {
            position: position + velocity * t0,
            velocity,
            yaw,
        },
        Trajectory::Sigmoid {
            start,
            velocity,
            amplitude,
            rate,
            midpoint,
            yaw,
        } => Trajectory::Sigmoid {
            // start + v·(τ + t0) + A·sig(τ + t0; a, b) = (start + v·t0) + v·τ + A·sig(τ; a, b − t0).
            start: start + velocity * t0,
            velocity,
            amplitude,
            rate,
            midpoint: midpoint - t0,
            yaw,
        },
        Trajectory::ConstantAcceleration { yaw, yaw_rate, .. } => {
            // The state at t0 extrapolates the same way (the motion is its own flow).
            let m = trajectory.state(t0);
            Trajectory::ConstantAcceleration {
                position: m.position,
                velocity: m.velocity,
                acceleration: m.acceleration,
                yaw_rate,
                yaw: yaw.map(|_| m.yaw),
            }
        }
        Trajectory::Waypoints { mut points, yaw } => {
            for p in &mut points {
                p.t -= t0;
            }
            Trajectory::Waypoints { points, yaw }
        }
    }
}

impl Environment for ScenarioEnvironment {
    fn sample_time(&self) -> f64 {
        self.scenario.sample_time
    }

    fn road_edges(&self) -> &[RoadEdge] {
        &self.edges
    }

    fn obstacles_at(&self, t: f64, out: &mut Vec<ObstacleState>) {
        out.clear();
        out.extend(self.scenario.obstacles.iter().map(|o| {
            let m = o.trajectory.state(t);
            ObstacleState {
                id: o.id.clone(),
                position: m.position,
                yaw: m.yaw,
                velocity: m.velocity,
                acceleration: m.acceleration,
                yaw_rate: m.yaw_rate,
                yaw_acceleration: m.yaw_acceleration,
                length: o.length,
                width: o.width,
            }
        }));
    }

    fn ego_footprint(&self) -> (f64, f64) {
        self.footprint
    }

    fn bicycle_parameters(&self) -> BicycleParameters {
        self.bicycle
    }

    fn road_edge_method(&self) -> RoadEdgeMethod {
        self.scenario.road_edge_method
    }
}

impl ClosedLoopReplay for ScenarioEnvironment {
    fn replay(
        &self,
        driver: &DriverParameters,
        initial: &LogSample,
        times: &[f64],
    ) -> Result<Vec<f64>, FitError> {
        let Some(&last) = times.last() else {
            return Ok(Vec::new());
        };
        let duration = (last - initial.t).max(self.scenario.sample_time);
        let scenario = self.replay_scenario(driver, initial, duration);
        let mut plant = build_plant(&scenario).map_err(|e| FitError::Replay(e.to_string()))?;
        // Only the two columns read below: a long replay's full trace is ~40 columns.
        let result = run_keeping(
            &scenario,
            plant.as_mut(),
            None,
            Some(&["t", "steering_wheel_angle"]),
        );
        let (Some(t), Some(swa)) = (
            result.trace.column("t"),
            result.trace.column("steering_wheel_angle"),
        ) else {
            return Err(FitError::Replay("the trace has no steering column".into()));
        };
        Ok(times
            .iter()
            .map(|&ti| interpolate(t, swa, ti - initial.t))
            .collect())
    }
}

/// One log's steering-wheel angles, rad, on the driver's grid: the driver's (the log
/// resampled to T_s) against the fitted model's (Figs. 24–26).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SteeringSeries {
    /// Times, s (the log's clock).
    pub times: Vec<f64>,
    /// The logged steering-wheel angle.
    pub driver: Vec<f64>,
    /// The fitted driver along the logged trajectory (open loop).
    pub open_loop: Vec<f64>,
    /// The fitted driver driving the scenario's plant from the log's initial state: one
    /// angle per time, or per time of the log's first
    /// [`FitOptions::closed_loop_max_seconds`] when the replay was capped (fewer than
    /// `times`), none when it was not run.
    pub closed_loop: Vec<f64>,
}

/// How one log was read (see [`crate::model::fitting::prepare`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogPreparation {
    /// The log's typical (median) step, s.
    pub step: f64,
    /// Where the snapshots' accelerations came from.
    pub accelerations: AccelerationSource,
    /// The differentiator's window, rows before the point in a typical driver step (the
    /// step's rows after its first), when it was used.
    pub half_window_rows: Option<usize>,
    /// How far the stamps disagree with the log's motion, s RMS
    /// ([`prepare::clock_disagreement`]), when the accelerations were differentiated.
    pub clock_disagreement: Option<f64>,
}

/// One steering timing tried.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingTrial {
    /// The convention.
    pub timing: SteeringTiming,
    /// The fitted parameters under it.
    pub parameters: Option<DriverParameters>,
    /// Its open-loop replay's mean |model − driver|, degrees of steering wheel (the
    /// residual the choice compares).
    pub open_loop_mean_abs_error_deg: Option<f64>,
    /// Why the fit failed under it.
    pub error: Option<String>,
}

/// A fit of scenario logs with its closed-loop statistics and the series behind them.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioFit {
    /// The fit; `closed_loop` is filled (Table 3 on the scenario's plant, logs pooled).
    pub result: FitResult,
    /// One series per log, in order.
    pub series: Vec<SteeringSeries>,
    /// The logs fitted, in order (handed back to the caller).
    pub logs: Vec<Log>,
    /// The steering timing the result is for.
    pub timing: SteeringTiming,
    /// Every timing tried (one, or both under [`TimingChoice::Auto`]).
    pub trials: Vec<TimingTrial>,
    /// Under [`TimingChoice::Auto`]: both timings read the same angles from these logs
    /// (rows inside every driver step), so one fit served both.
    pub timings_coincide: bool,
    /// How each log was read, in order.
    pub preparation: Vec<LogPreparation>,
    /// Wall-clock seconds of the phases, each measured on its own: the estimation (every
    /// timing tried: the resampling, the T_p profile, the final fit), the open-loop replays
    /// and the closed-loop replay (0 when not run). With one timing to try the two replays
    /// run at the same time, so the three add up to more than the fit's wall clock.
    pub phase_seconds: [f64; 3],
}

/// One closed-loop replay's steering-wheel angles, or why it failed.
type Replayed = Result<Vec<f64>, FitError>;

/// Where the fit takes `log`'s accelerations from: its columns; else, when `differentiate`
/// and it has rows enough, its velocities differentiated; else the bicycle model.
pub fn acceleration_source(log: &Log, differentiate: bool) -> AccelerationSource {
    if log.has_accelerations() {
        AccelerationSource::Logged
    } else if differentiate && log.len() >= prepare::MIN_WINDOW_ROWS {
        AccelerationSource::Differentiated
    } else {
        AccelerationSource::BicycleModel
    }
}

/// How `log` is read for the fit by a driver at sample time `ts`: its step, the
/// accelerations' source, and with differentiated accelerations how far its stamps disagree
/// with its motion.
pub fn log_preparation(log: &Log, differentiate: bool, ts: f64) -> LogPreparation {
    let step = typical_step(log);
    let accelerations = acceleration_source(log, differentiate);
    let half_window_rows =
        (accelerations == AccelerationSource::Differentiated).then(|| window_rows_before(step, ts));
    let clock_disagreement = (accelerations == AccelerationSource::Differentiated)
        .then(|| prepare::clock_disagreement(log))
        .flatten();
    LogPreparation {
        step,
        accelerations,
        half_window_rows,
        clock_disagreement,
    }
}

/// Fit the human parameters (§4.2) to logs of one driver in their scenarios, then replay the
/// fitted driver open loop along each log and closed loop on each scenario's plant from the
/// log's initial state (Table 3 for both).
///
/// Each log is read on the driver's grid by [`Log::resample_for_fit`]: the angle in effect
/// at each driver step under the steering timing, and the log's accelerations, or those
/// differentiated from its velocities where it has none. Under [`TimingChoice::Auto`] the
/// fit runs under both timings and keeps the one whose open-loop replay has the smaller
/// mean |error| against its own reading of the log (a wrong timing puts the model a step
/// out of phase with the angles); the closed-loop replay then runs for that one only, over
/// at most [`FitOptions::closed_loop_max_seconds`] of each log from its first sample (the
/// series' `closed_loop` is then that stretch, and so are the closed-loop statistics).
pub fn fit_scenario_logs(
    logs: Vec<(Log, &ScenarioEnvironment)>,
    options: &FitOptions,
) -> Result<ScenarioFit, FitError> {
    fit_scenario_logs_with(logs, options, true)
}

/// [`fit_scenario_logs`] without the closed-loop replay when `closed_loop` is false: the
/// result's `closed_loop` is then `None` and the series' `closed_loop` empty (for recovery
/// studies and benches that measure the fit alone).
pub fn fit_scenario_logs_with(
    logs: Vec<(Log, &ScenarioEnvironment)>,
    options: &FitOptions,
    closed_loop: bool,
) -> Result<ScenarioFit, FitError> {
    let replay_closed_loop = closed_loop;
    let envs: Vec<&ScenarioEnvironment> = logs.iter().map(|(_, e)| *e).collect();
    let pairs: Vec<(Log, &dyn Environment)> = logs
        .into_iter()
        .map(|(l, e)| (l, e as &dyn Environment))
        .collect();
    let preparation: Vec<LogPreparation> = pairs
        .iter()
        .map(|(l, env)| log_preparation(l, options.differentiate_accelerations, env.sample_time()))
        .collect();
    // A log with rows inside every driver step reads the same angles under both timings
    // (they differ only at the steps' instants): one fit then serves both.
    let coincide = || {
        pairs.iter().all(|(l, env)| {
            let grid = l.grid(env.sample_time());
            l.grid_angles(&grid, SteeringTiming::Commanded)
                == l.grid_angles(&grid, SteeringTiming::Measured)
        })
    };
    let timings: &[SteeringTiming] = match options.steering_timing {
        TimingChoice::Commanded => &[SteeringTiming::Commanded],
        TimingChoice::Measured => &[SteeringTiming::Measured],
        TimingChoice::Auto if coincide() => &[SteeringTiming::Commanded],
        TimingChoice::Auto => &[SteeringTiming::Commanded, SteeringTiming::Measured],
    };
    let timings_coincide = options.steering_timing == TimingChoice::Auto && timings.len() == 1;
    // With one timing to try, the closed-loop replay needs nothing from the open-loop one:
    // both run at once (`rayon::join`), each on its own thread.
    let overlap = replay_closed_loop && timings.len() == 1;
    let cap = options
        .closed_loop_max_seconds
        .filter(|s| s.is_finite() && *s > 0.0);
    let mut trials = Vec::new();
    type Best = (
        SteeringTiming,
        fitting::Estimated,
        Vec<Vec<f64>>,
        FitResult,
        Option<Vec<Replayed>>,
    );
    let mut best: Option<Best> = None;
    let mut first_error = None;
    // Wall-clock seconds: the estimations, the open-loop replays, the closed-loop replay.
    let (mut estimate_s, mut open_loop_s, mut closed_loop_s) = (0.0, 0.0, 0.0);
    for &timing in timings {
        // Resampled to T_s straight from the originals: no full-rate copy is made.
        let clock = std::time::Instant::now();
        let estimated =
            fitting::estimate_parameters_with(&pairs, options, &PaperModel, |log, ts| {
                let differentiate = acceleration_source(log, options.differentiate_accelerations)
                    == AccelerationSource::Differentiated;
                log.resample_for_fit(ts, timing, differentiate)
            });
        estimate_s += clock.elapsed().as_secs_f64();
        let outcome = estimated.and_then(|e| {
            let driver = e.parameters;
            let open = || {
                let clock = std::time::Instant::now();
                let series: Vec<Vec<f64>> = e
                    .resampled
                    .par_iter()
                    .zip(envs.par_iter())
                    .map(|(r, env)| fitting::open_loop_replay(r, *env, &PaperModel, &driver))
                    .collect();
                (series, clock.elapsed().as_secs_f64())
            };
            let closed = || {
                overlap.then(|| {
                    let clock = std::time::Instant::now();
                    let replayed = closed_loop_replays(&e, &envs, &driver, cap);
                    (replayed, clock.elapsed().as_secs_f64())
                })
            };
            let ((open_loop, open_s), closed) = rayon::join(open, closed);
            open_loop_s += open_s;
            let closed = closed.map(|(replayed, seconds)| {
                closed_loop_s += seconds;
                replayed
            });
            let result = e.finish(&open_loop)?;
            Ok((e, open_loop, result, closed))
        });
        match outcome {
            Ok((e, open_loop, result, closed)) => {
                let mae = result.open_loop.mean_abs_error_deg;
                trials.push(TimingTrial {
                    timing,
                    parameters: Some(result.parameters),
                    open_loop_mean_abs_error_deg: Some(mae),
                    error: None,
                });
                let better = best
                    .as_ref()
                    .is_none_or(|(_, _, _, b, _)| mae < b.open_loop.mean_abs_error_deg);
                if better {
                    best = Some((timing, e, open_loop, result, closed));
                }
            }
            Err(err) => {
                trials.push(TimingTrial {
                    timing,
                    parameters: None,
                    open_loop_mean_abs_error_deg: None,
                    error: Some(err.to_string()),
                });
                first_error.get_or_insert(err);
            }
        }
    }
    let Some((timing, estimated, open_loop, mut result, closed)) = best else {
        return Err(first_error.unwrap_or(FitError::NoLogs));
    };
    let driver = estimated.parameters;
    let closed_loop: Vec<Replayed> = match closed {
        Some(replayed) => replayed,
        None if replay_closed_loop => {
            let clock = std::time::Instant::now();
            let replayed = closed_loop_replays(&estimated, &envs, &driver, cap);
            closed_loop_s += clock.elapsed().as_secs_f64();
            replayed
        }
        None => estimated.resampled.iter().map(|_| Ok(Vec::new())).collect(),
    };
    let series = open_loop
        .into_iter()
        .zip(closed_loop)
        .zip(pairs.iter().zip(&estimated.resampled))
        .map(|((open_loop, closed_loop), ((log, env), r))| {
            // The driver's angles as the replay's trace holds them (the command made at
            // t_k): the log's own rows when they are commanded, the angle in effect one
            // step later when they are measured.
            let driver = match timing {
                SteeringTiming::Commanded => log
                    .resample(env.sample_time())
                    .steering_wheel_angles()
                    .to_vec(),
                SteeringTiming::Measured => {
                    let a = r.steering_wheel_angles();
                    (0..a.len()).map(|k| a[(k + 1).min(a.len() - 1)]).collect()
                }
            };
            Ok(SteeringSeries {
                times: r.times().to_vec(),
                driver,
                open_loop,
                closed_loop: closed_loop?,
            })
        })
        .collect::<Result<Vec<_>, FitError>>()?;
    let model: Vec<f64> = series
        .iter()
        .flat_map(|s| s.closed_loop.iter().copied())
        .collect();
    // Against the rows the closed loop drove (its first rows when it was capped).
    let logged: Vec<f64> = series
        .iter()
        .flat_map(|s| {
            s.driver[..s.closed_loop.len().min(s.driver.len())]
                .iter()
                .copied()
        })
        .collect();
    if replay_closed_loop {
        result.closed_loop = Some(fitting::statistics(&model, &logged)?);
    }
    let phase_seconds = [estimate_s, open_loop_s, closed_loop_s];
    Ok(ScenarioFit {
        phase_seconds,
        result,
        series,
        logs: pairs.into_iter().map(|(l, _)| l).collect(),
        timing,
        trials,
        timings_coincide,
        preparation,
    })
}

/// The closed-loop replay of `driver` from each resampled log's first sample on its
/// environment's plant, the logs in parallel: over the whole log, or over its rows within
/// `cap` seconds of the first ([`FitOptions::closed_loop_max_seconds`]; at least one row).
fn closed_loop_replays(
    estimated: &fitting::Estimated,
    envs: &[&ScenarioEnvironment],
    driver: &DriverParameters,
    cap: Option<f64>,
) -> Vec<Replayed> {
    estimated
        .resampled
        .par_iter()
        .zip(envs.par_iter())
        .map(|(r, env)| {
            let times = r.times();
            let rows = cap.map_or(times.len(), |c| {
                let t0 = times.first().copied().unwrap_or(0.0);
                times.partition_point(|&t| t - t0 <= c).max(1)
            });
            env.replay(driver, &r.sample(0), &times[..rows.min(times.len())])
        })
        .collect()
}

/// The log with each row's steering-wheel angle replaced by the previous row's (the first
/// row keeps its own).
///
/// // Why: a log row k, like a trace row, holds the state at t_k and the steering the driver
/// // commanded at t_k from that state and the wheel angle in effect before it, δ_{k−1}:
/// //   swa_k = swa_{k−1} + Δδ(state_k, swa_{k−1})            (eqs. 46, 48, 49).
/// // The fitting reads a row as (state_k, δ_k) and regresses swa_{k+1} − swa_k on the
/// // snapshot at (state_k, δ_k), i.e. it assumes swa_{k+1} = swa_k + Δδ(state_k, swa_k):
/// // the state one step early. With swa'_k = swa_{k−1},
/// //   swa'_{k+1} − swa'_k = swa_k − swa_{k−1} = Δδ(state_k, swa'_k),
/// // exactly the fitting's form, so a trace fits back to its driver.
pub fn command_aligned(log: &Log) -> Log {
    let swa = log.steering_wheel_angles();
    let shifted = (0..log.len()).map(|i| swa[i.saturating_sub(1)]).collect();
    // The values are the validated log's own, one per row: still valid (accelerations kept).
    log.with_steering_wheel_angles(shifted)
        .expect("a validated log with its own angles moved stays valid")
}

/// Linear interpolation of (`t`, `v`) at `x`, held constant outside (a run stopped by a
/// collision holds its last steering).
fn interpolate(t: &[f64], v: &[f64], x: f64) -> f64 {
    let n = t.len().min(v.len());
    if n == 0 {
        return 0.0;
    }
    if x <= t[0] {
        return v[0];
    }
    if x >= t[n - 1] {
        return v[n - 1];
    }
    let j = t[..n].partition_point(|&ti| ti <= x).clamp(1, n - 1);
    let (a, b) = (j - 1, j);
    let w = if t[b] > t[a] {
        (x - t[a]) / (t[b] - t[a])
    } else {
        0.0
    };
    v[a] + w * (v[b] - v[a])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::scenario::trajectory::Waypoint;

    #[test]
    fn shifted_trajectories_agree_with_the_original_later() {
        let cases = [
            Trajectory::ConstantVelocity {
                position: Vec2::new(1.0, 2.0),
                velocity: Vec2::new(3.0, -0.5),
                yaw: None,
            },
            Trajectory::Sigmoid {
                start: Vec2::new(10.0, 1.0),
                velocity: Vec2::new(12.0, 0.0),
                amplitude: Vec2::new(0.0, -3.0),
                rate: 1.7,
                midpoint: 2.5,
                yaw: None,
            },
            Trajectory::Waypoints {
                points: vec![
                    Waypoint {
                        t: 0.0,
                        position: Vec2::new(0.0, 0.0),
                    },
                    Waypoint {
                        t: 2.0,
                        position: Vec2::new(20.0, 1.0),
                    },
                    Waypoint {
                        t: 4.0,
                        position: Vec2::new(40.0, 4.0),
                    },
                ],
                yaw: None,
            },
        ];
        for traj in &cases {
            let s = shifted(traj, 1.3);
            for tau in [0.0, 0.4, 1.9, 3.5] {
                let a = traj.state(tau + 1.3);
                let b = s.state(tau);
                assert!((a.position - b.position).norm() < 1e-9, "{traj:?} at {tau}");
                assert!((a.velocity - b.velocity).norm() < 1e-9, "{traj:?} at {tau}");
                assert!((a.yaw - b.yaw).abs() < 1e-9, "{traj:?} at {tau}");
            }
        }
    }

    #[test]
    fn interpolation_is_linear_inside_and_held_outside() {
        let t = [0.0, 1.0, 3.0];
        let v = [0.0, 2.0, -2.0];
        assert_eq!(interpolate(&t, &v, -1.0), 0.0);
        assert!((interpolate(&t, &v, 0.5) - 1.0).abs() < 1e-12);
        assert!((interpolate(&t, &v, 2.0) - 0.0).abs() < 1e-12);
        assert_eq!(interpolate(&t, &v, 1.0), 2.0);
        assert_eq!(interpolate(&t, &v, 5.0), -2.0);
    }

    #[test]
    fn one_open_loop_replay_serves_the_fit_and_the_series() {
        use crate::model::scenario::ScenarioSpec;
        let env_spec = serde_json::json!({"builtin": "ninety_degree_turn", "speed_kmh": 30.0,
                                          "exit_length": 60.0, "duration": 25.0});
        let mut run_spec = env_spec.clone();
        run_spec["trace_step"] = serde_json::json!(0.01);
        run_spec["driver"] = serde_json::json!({"sensitivity_gain": 0.92,
            "min_difficulty": 0.05, "max_steering_wheel_rate": 2.46});
        let resolve = |v| {
            ScenarioSpec::from_value(v)
                .and_then(|s| s.resolve())
                .expect("a valid spec")
        };
        let trace = super::super::simulate::simulate(&resolve(run_spec))
            .expect("runs")
            .trace;
        let log = Log::from_csv(trace.to_csv().as_bytes(), 100_000).expect("a valid log");
        let env = ScenarioEnvironment::new(resolve(env_spec)).expect("the plant builds");
        let options = FitOptions::default();
        let fit = fit_scenario_logs(vec![(log.clone(), &env)], &options).expect("fits");

        // The plain fit of the command-aligned log, which replays open loop on its own.
        let aligned: Vec<(Log, &dyn Environment)> = vec![(command_aligned(&log), &env)];
        let reference = fitting::fit(&aligned, &options).expect("fits");
        assert!(reference.samples.informative > 0);
        assert_eq!(fit.result.parameters, reference.parameters);
        assert_eq!(fit.result.estimators, reference.estimators);
        assert_eq!(fit.result.samples, reference.samples);
        assert_eq!(fit.result.open_loop, reference.open_loop);

        // The series: the original log resampled, replayed open loop and closed loop.
        let driver = fit.result.parameters;
        let r = log.resample(env.sample_time());
        let series = &fit.series[0];
        assert_eq!(series.times, r.times());
        assert_eq!(series.driver, r.steering_wheel_angles());
        assert_eq!(
            series.open_loop,
            fitting::open_loop_replay(&r, &env, &PaperModel, &driver)
        );
        assert_eq!(
            series.closed_loop,
            env.replay(&driver, &r.sample(0), r.times())
                .expect("replays")
        );
        assert_eq!(
            fit.result.closed_loop,
            Some(fitting::closed_loop_statistics(&log, &env, &env, &driver).expect("statistics"))
        );
        assert_eq!(fit.logs, vec![log]);
    }
}

//! The 14-DOF vehicle against closed-form cases, symmetries and its own finer-step runs.

use tdsteer::model::plant::{Controls, Plant};
use tdsteer::model::types::Vec2;
use tdsteer::model::vehicle::tire::{self, TireCoefficients};
use tdsteer::model::vehicle::{GRAVITY, Integrator, Vehicle, VehicleParameters};

/// Outer sample interval of the runs here, s (the plant sub-steps inside).
const DT: f64 = 0.01;

fn sedan_at(speed: f64) -> Vehicle {
    Vehicle::new(VehicleParameters::sedan(), Vec2::zeros(), 0.0, speed)
}

/// Drive torque that holds `target` speed: the resistances plus a proportional term on the
/// effective mass (car plus wheel inertia), 2 /s.
fn holding_torque(car: &Vehicle, target: f64) -> f64 {
    let p = car.params();
    let (u, _) = car.body_velocity();
    let m_eff = p.mass + 4.0 * p.wheel_inertia / p.wheel_radius.powi(2);
    let force = m_eff * 2.0 * (target - u)
        + 0.5 * p.drag_coefficient * u * u
        + p.rolling_resistance * p.mass * GRAVITY;
    (force * p.wheel_radius).max(0.0)
}

/// Runs for `duration` with the road-wheel angle `delta(t)`, holding `hold` speed if given.
fn run(car: &mut Vehicle, duration: f64, hold: Option<f64>, delta: impl Fn(f64) -> f64) {
    let steps = (duration / DT).round() as usize;
    for k in 0..steps {
        let t = k as f64 * DT;
        let drive_torque = hold.map_or(0.0, |u| holding_torque(car, u));
        car.step(
            &Controls {
                road_wheel_angle: delta(t),
                drive_torque,
                brake_torque: 0.0,
            },
            DT,
        );
    }
}

fn step_steer(t: f64) -> f64 {
    if t >= 1.0 { 0.02 } else { 0.0 }
}

#[test]
fn static_wheel_loads_sum_to_weight_and_split_by_lever_rule() {
    let car = sedan_at(0.0);
    let p = car.params();
    let loads = car.wheel_loads();
    let weight = p.mass * GRAVITY;
    let sum: f64 = loads.iter().sum();
    assert!((sum - weight).abs() < 1e-9 * weight, "{sum} vs {weight}");
    // Front axle share l_r/L of the whole car's centre of mass.
    let (l_f, l_r) = p.cg_to_axles();
    let front = loads[0] + loads[1];
    assert!((front - weight * l_r / (l_f + l_r)).abs() < 1e-9 * weight);
    assert_eq!(loads[0], loads[1]);
    assert_eq!(loads[2], loads[3]);
    assert_eq!(loads, p.static_wheel_loads());
}

#[test]
fn settled_car_stays_on_its_springs() {
    // Standing still with no controls, nothing moves: the zero state is the equilibrium.
    let mut car = sedan_at(0.0);
    run(&mut car, 2.0, None, |_| 0.0);
    let (roll, pitch) = car.roll_pitch();
    assert!(car.heave().abs() < 1e-9, "heave {}", car.heave());
    assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-9, "{roll} {pitch}");
    let k = car.kinematics();
    assert!(k.position.norm() < 1e-9, "{:?}", k.position);
}

#[test]
fn straight_driving_stays_straight() {
    let yaw0 = 0.7;
    let mut car = Vehicle::new(VehicleParameters::sedan(), Vec2::new(3.0, -2.0), yaw0, 22.2);
    run(&mut car, 10.0, Some(22.2), |_| 0.0);
    let k = car.kinematics();
    let along = Vec2::new(yaw0.cos(), yaw0.sin());
    let d = k.position - Vec2::new(3.0, -2.0);
    let across = d.x * along.y - d.y * along.x;
    assert!(across.abs() < 1e-6, "lateral drift {across}");
    assert!((k.yaw - yaw0).abs() < 1e-9, "yaw drift {}", k.yaw - yaw0);
    // It did travel: about 222 m.
    let travelled = d.dot(&along);
    assert!((travelled - 222.0).abs() < 2.0, "{travelled}");
    assert!(car.roll_pitch().0.abs() < 1e-9);
}

/// Steady yaw-rate gain of the linear bicycle with the same parameters.
///
/// Steady state of the single track: F_yf + F_yr = m·u·r, l_f·F_yf = l_r·F_yr, with
/// F_yf = C_f·(δ − (v + l_f·r)/u) and F_yr = C_r·(−(v − l_r·r)/u). The moment balance gives
/// F_yf = m·u·r·l_r/L and F_yr = m·u·r·l_f/L; the slip angles are α_f = m·u·r·l_r/(L·C_f)
/// and α_r = m·u·r·l_f/(L·C_r); kinematics gives δ − α_f + α_r = L·r/u. So
/// δ = L·r/u + K_us·u·r with K_us = m·(l_r/C_f − l_f/C_r)/L, and r/δ = u/(L + K_us·u²).
fn bicycle_yaw_gain(p: &VehicleParameters, u: f64) -> f64 {
    let b = p.bicycle();
    let l = b.cg_to_front + b.cg_to_rear;
    let k_us = b.mass
        * (b.cg_to_rear / b.front_cornering_stiffness - b.cg_to_front / b.rear_cornering_stiffness)
        / l;
    u / (l + k_us * u * u)
}

#[test]
fn steady_cornering_matches_the_bicycle_yaw_gain() {
    let p = VehicleParameters::sedan();
    let b = p.bicycle();
    let l = b.cg_to_front + b.cg_to_rear;
    // The sedan understeers: the gain at 35 m/s is well below the neutral u/L, so the
    // comparison can tell the two apart.
    assert!(bicycle_yaw_gain(&p, 35.0) < 0.85 * 35.0 / l);
    for u in [10.0, 20.0, 35.0] {
        // A steer that asks for about 1 m/s², the linear range.
        let delta = 1.0 / (u * bicycle_yaw_gain(&p, u));
        let mut car = sedan_at(u);
        run(&mut car, 8.0, Some(u), |_| delta);
        let k = car.kinematics();
        let speed = k.longitudinal_speed();
        let expected = bicycle_yaw_gain(&p, speed);
        let gain = k.yaw_rate / delta;
        let err = (gain - expected) / expected;
        eprintln!("u {u}: r/δ {gain:.4} vs bicycle {expected:.4} ({err:+.4})");
        assert!(
            err.abs() < 0.05,
            "u {u}: r/δ {gain} vs bicycle {expected} ({err:+.4})"
        );
        // Steady: lateral acceleration = u·r.
        let ay = car.lateral_acceleration();
        assert!((ay - speed * k.yaw_rate).abs() < 0.02 * ay.abs(), "{ay}");
        // Body rolls out of the left turn: positive roll, right side down.
        assert!(car.roll_pitch().0 > 0.0);
        let loads = car.wheel_loads();
        assert!(loads[1] > loads[0] && loads[3] > loads[2], "{loads:?}");
    }
}

#[test]
fn mirrored_steer_mirrors_the_motion() {
    let sine = |t: f64| 0.04 * (2.0 * std::f64::consts::PI * 0.7 * t).sin();
    let mut left = sedan_at(25.0);
    let mut right = sedan_at(25.0);
    run(&mut left, 6.0, Some(25.0), sine);
    run(&mut right, 6.0, Some(25.0), |t| -sine(t));
    let (kl, kr) = (left.kinematics(), right.kinematics());
    assert!(kl.position.y.abs() > 1.0, "the manoeuvre moved sideways");
    let tol = 1e-9;
    assert!((kl.position.x - kr.position.x).abs() < tol);
    assert!((kl.position.y + kr.position.y).abs() < tol);
    assert!((kl.yaw + kr.yaw).abs() < tol);
    assert!((kl.yaw_rate + kr.yaw_rate).abs() < tol);
    assert!((left.lateral_acceleration() + right.lateral_acceleration()).abs() < 1e-7);
    let ((rl, pl), (rr, pr)) = (left.roll_pitch(), right.roll_pitch());
    assert!((rl + rr).abs() < tol && (pl - pr).abs() < tol);
    let (wl, wr) = (left.wheel_loads(), right.wheel_loads());
    for (a, b) in [(0, 1), (1, 0), (2, 3), (3, 2)] {
        assert!((wl[a] - wr[b]).abs() < 1e-6, "{wl:?} {wr:?}");
    }
}

fn peak_lateral_acceleration(mu: f64) -> (f64, f64) {
    let p = VehicleParameters {
        friction_coefficient: mu,
        ..VehicleParameters::sedan()
    };
    let mut car = Vehicle::new(p, Vec2::zeros(), 0.0, 25.0);
    let mut peak: f64 = 0.0;
    let mut tire_excess: f64 = 0.0;
    // Steer ramps to 0.12 rad over 1 s: the linear model would ask for 20 m/s².
    for k in 0..300 {
        let t = k as f64 * DT;
        let delta = 0.12 * (t / 1.0).min(1.0);
        car.step(
            &Controls {
                road_wheel_angle: delta,
                ..Controls::default()
            },
            DT,
        );
        peak = peak.max(car.lateral_acceleration().abs());
        for t in car.tires() {
            let f = t.longitudinal_force.hypot(t.lateral_force);
            tire_excess = tire_excess.max(f - mu * t.normal_load);
        }
    }
    (peak, tire_excess)
}

#[test]
fn lateral_acceleration_saturates_near_mu_g() {
    for mu in [1.0, 0.5] {
        let (peak, excess) = peak_lateral_acceleration(mu);
        let mug = mu * GRAVITY;
        eprintln!("μ {mu}: peak a_y {peak:.3} m/s² = {:.3}·μg", peak / mug);
        assert!(
            peak > 0.75 * mug && peak < 1.05 * mug,
            "μ {mu}: peak a_y {peak} vs μg {mug}"
        );
        assert!(excess <= 1e-9, "a tire exceeded μ·F_z by {excess} N");
    }
}

/// Final position of the 10 s step steer at 80 km/h with a given integrator.
fn step_steer_position(integrator: Integrator) -> Vec2 {
    let mut car = sedan_at(80.0 / 3.6).with_integrator(integrator);
    run(&mut car, 10.0, Some(80.0 / 3.6), step_steer);
    car.kinematics().position
}

#[test]
fn integrator_error_against_finer_step() {
    let h = tdsteer::model::vehicle::DEFAULT_MAX_STEP;
    let coarse = step_steer_position(Integrator::Ros2 { max_step: h });
    let fine = step_steer_position(Integrator::Ros2 { max_step: h / 10.0 });
    let rk4 = step_steer_position(Integrator::Rk4 { max_step: 0.001 });
    let rk4_fine = step_steer_position(Integrator::Rk4 { max_step: 0.0001 });
    let e_ros2 = (coarse - fine).norm();
    let e_rk4 = (rk4 - rk4_fine).norm();
    let e_methods = (fine - rk4_fine).norm();
    eprintln!(
        "ROS2 {h} s vs {} s: {e_ros2:.3e} m; RK4 1 ms vs 0.1 ms: {e_rk4:.3e} m; \
         ROS2 fine vs RK4 fine: {e_methods:.3e} m; path length {:.1} m",
        h / 10.0,
        fine.norm()
    );
    // The manoeuvre turns: the comparison is not of straight lines.
    assert!(fine.y.abs() > 50.0, "{fine:?}");
    assert!(e_ros2 < 1e-3, "ROS2 error {e_ros2} m");
    // Both methods converge to the same trajectory.
    assert!(e_methods < 1e-4, "ROS2 and RK4 disagree by {e_methods} m");
}

#[test]
fn default_step_is_stable_at_low_speed() {
    // The wheel spin's time constant falls with speed (≈1 ms at 4 m/s): the implicit spin
    // update must keep the 5 ms default stable where explicit RK4 at 5 ms would not.
    let run_low = |integrator| {
        let mut car = sedan_at(4.0).with_integrator(integrator);
        run(&mut car, 10.0, Some(4.0), |_| 0.1);
        car.kinematics()
    };
    let coarse = run_low(Integrator::default());
    let fine = run_low(Integrator::Rk4 { max_step: 0.0002 });
    assert!(coarse.position.x.is_finite() && coarse.yaw.is_finite());
    let err = (coarse.position - fine.position).norm();
    assert!(err < 0.05, "low-speed error {err} m");
}

#[test]
fn free_rolling_car_slows_from_drag_and_rolling_resistance_only() {
    let p = VehicleParameters::sedan();
    let u0 = 80.0 / 3.6;
    let mut car = sedan_at(u0);
    // Expected: (m + 4·I_w/R²)·u̇ = −½·c_d·u² − f_r·m·g, integrated finely.
    let m_eff = p.mass + 4.0 * p.wheel_inertia / p.wheel_radius.powi(2);
    let decel = |u: f64| {
        (0.5 * p.drag_coefficient * u * u + p.rolling_resistance * p.mass * GRAVITY) / m_eff
    };
    let mut u_expected = u0;
    let mut previous = u0;
    for _ in 0..1000 {
        car.step(&Controls::default(), DT);
        for _ in 0..10 {
            u_expected -= decel(u_expected) * DT / 10.0;
        }
        let (u, v) = car.body_velocity();
        assert!(u < previous, "speed must fall monotonically");
        assert!(v.abs() < 1e-12);
        previous = u;
    }
    let (u, _) = car.body_velocity();
    assert!(u0 - u > 2.0 && u0 - u < 3.5, "lost {} m/s in 10 s", u0 - u);
    assert!(
        (u - u_expected).abs() < 0.01 * (u0 - u_expected),
        "{u} vs {u_expected}"
    );
    // The wheels roll: tiny negative slip, no skid.
    for t in car.tires() {
        assert!(
            t.slip_ratio < 0.0 && t.slip_ratio > -1e-3,
            "{}",
            t.slip_ratio
        );
    }
    assert!(car.kinematics().yaw.abs() < 1e-12);
}

#[test]
fn braking_pitches_nose_down_and_shifts_load_forward() {
    let mut car = sedan_at(25.0);
    for _ in 0..100 {
        car.step(
            &Controls {
                brake_torque: 3000.0,
                ..Controls::default()
            },
            DT,
        );
    }
    let (_, pitch) = car.roll_pitch();
    assert!(pitch > 0.0, "pitch {pitch}");
    let loads = car.wheel_loads();
    let stat = car.params().static_wheel_loads();
    assert!(loads[0] > stat[0] && loads[2] < stat[2], "{loads:?}");
    // 3000 N·m over R = 0.344 m is about 8.7 kN: well under the friction limit.
    let ax = car.longitudinal_acceleration();
    let p = car.params();
    let expected = -(3000.0 / p.wheel_radius) / p.mass;
    assert!(
        (ax - expected).abs() < 0.1 * expected.abs(),
        "{ax} vs {expected}"
    );
}

#[test]
fn bicycle_stiffness_is_the_tire_slope_at_static_load() {
    let p = VehicleParameters::sedan();
    let b = p.bicycle();
    let loads = p.static_wheel_loads();
    let slope = |c: &TireCoefficients, fz: f64| {
        let e = 1e-6;
        (tire::forces(c, fz, 0.0, e).lateral - tire::forces(c, fz, 0.0, -e).lateral) / (2.0 * e)
    };
    let cf = 2.0 * slope(&p.tire_coefficients(true), loads[0]);
    let cr = 2.0 * slope(&p.tire_coefficients(false), loads[2]);
    assert!((b.front_cornering_stiffness - cf).abs() < 1e-6 * cf);
    assert!((b.rear_cornering_stiffness - cr).abs() < 1e-6 * cr);
    assert_eq!(b.mass, p.mass);
    assert!((b.cg_to_front + b.cg_to_rear - p.wheelbase()).abs() < 1e-12);
    assert_eq!(b.steering_ratio, 16.0);
    // Around CommonRoad's K_y/F_z = 21.92 /rad at the static load (rear, unscaled).
    let per_load = b.rear_cornering_stiffness / (2.0 * loads[2]);
    assert!((per_load - 21.92).abs() < 1.0, "{per_load}");
}

#[test]
fn tire_slip_slope_matches_finite_differences() {
    let c = VehicleParameters::sedan().tire_coefficients(false);
    for fz in [1000.0, 3000.0, 6000.0] {
        for kappa in [-0.3, -0.05, 0.0, 0.02, 0.1, 0.4] {
            // Pure longitudinal slip (the blend weights are constant there).
            let e = 1e-7;
            let fd = (tire::forces(&c, fz, kappa + e, 0.0).longitudinal
                - tire::forces(&c, fz, kappa - e, 0.0).longitudinal)
                / (2.0 * e);
            let f = tire::forces(&c, fz, kappa, 0.0);
            assert!(
                (f.longitudinal_slope - fd).abs() < 1e-5 * (fd.abs() + fz),
                "Fz {fz} κ {kappa}: {} vs {fd}",
                f.longitudinal_slope
            );
        }
    }
}

#[test]
fn tire_force_is_odd_bounded_and_combined() {
    let c = VehicleParameters::sedan().tire_coefficients(true);
    let fz = 3000.0;
    let mut peak_lateral: f64 = 0.0;
    for i in -40..=40 {
        for j in -30..=30 {
            let kappa = i as f64 * 0.01;
            let tan_alpha = j as f64 * 0.01;
            let f = tire::forces(&c, fz, kappa, tan_alpha);
            let m = tire::forces(&c, fz, -kappa, -tan_alpha);
            assert!((f.longitudinal + m.longitudinal).abs() < 1e-9);
            assert!((f.lateral + m.lateral).abs() < 1e-9);
            assert!(f.longitudinal.hypot(f.lateral) <= c.friction * fz * (1.0 + 1e-12));
            if kappa == 0.0 {
                peak_lateral = peak_lateral.max(f.lateral.abs());
            }
        }
    }
    // The pure lateral curve reaches the friction limit.
    assert!(peak_lateral > 0.99 * fz, "{peak_lateral}");
    // A driven tire has less side force than a free-rolling one at the same slip angle.
    let free = tire::forces(&c, fz, 0.0, 0.05).lateral;
    let driven = tire::forces(&c, fz, 0.1, 0.05).lateral;
    assert!(driven < 0.8 * free, "{driven} vs {free}");
}

#[test]
fn validation_names_each_bad_field() {
    assert_eq!(VehicleParameters::sedan().validate(), Ok(()));
    let p = VehicleParameters {
        mass: -1.0,
        wheel_radius: f64::NAN,
        brake_front_fraction: 1.5,
        tire_shape_lateral: 0.9,
        ..VehicleParameters::sedan()
    };
    let err = p.validate().expect_err("four bad fields");
    let fields = err.fields();
    for f in [
        "mass",
        "wheel_radius",
        "brake_front_fraction",
        "tire_shape_lateral",
    ] {
        assert!(fields.contains(&f), "{f} missing from {fields:?}");
    }
    assert_eq!(fields.len(), 4, "{fields:?}");
    assert!(err.to_string().contains("wheel_radius"));
    // Unsprung masses heavier than the car.
    let p = VehicleParameters {
        mass: 100.0,
        ..VehicleParameters::sedan()
    };
    assert_eq!(p.validate().expect_err("too light").fields(), vec!["mass"]);
    assert!(Vehicle::try_new(p, Vec2::zeros(), 0.0, 10.0).is_err());
}

#[test]
fn parameters_override_by_name_and_reject_unknown_fields() {
    let p: VehicleParameters = serde_json::from_str(r#"{"mass": 1600}"#).expect("valid json");
    assert_eq!(p.mass, 1600.0);
    assert_eq!(
        VehicleParameters {
            mass: 1600.0,
            ..VehicleParameters::sedan()
        },
        p
    );
    assert!(serde_json::from_str::<VehicleParameters>(r#"{"mas": 1600}"#).is_err());
    let back: VehicleParameters =
        serde_json::from_str(&serde_json::to_string(&p).expect("serialises")).expect("parses");
    assert_eq!(back, p);
}

#[test]
fn steering_is_clipped_to_the_road_wheel_limit() {
    let mut a = sedan_at(10.0);
    let mut b = sedan_at(10.0);
    let max = a.params().max_road_wheel_angle;
    run(&mut a, 1.0, None, |_| 5.0);
    run(&mut b, 1.0, None, |_| max);
    assert_eq!(a.kinematics(), b.kinematics());
}

//! Issue 13's recovery matrix: every case of `tdsteer::fit::recovery` logged four ways (the
//! noisy 100 Hz log over five seeds), fitted back under `steering_timing: auto`, printed as
//! a table with the K_sen, TD_min and rate errors and the seed RMS. Not a timing benchmark:
//! `cargo bench --bench fit_recovery` prints the figures docs/fidelity.md records (also
//! `cargo test --release --test it fitting_logs -- --ignored --nocapture`, which includes this file).
//! `TDSTEER_VEHICLE_PAIR=1` prints the size of an unstated vehicle instead;
//! `TDSTEER_WRITE_EXAMPLE=DIR` writes examples/fit/.

use tdsteer::fit::recovery::{self, Variant};
use tdsteer::model::fitting::TimingChoice;

/// Write examples/fit/: Table 4's driver 3 without preview on the built-in turn at 50 km/h
/// (as committed), logged at 100 Hz with the measured angle and no acceleration columns,
/// and its environment.
pub fn write_example(dir: &str) {
    let mut case = recovery::cases().swap_remove(2);
    case.driver.preview_time = 0.0;
    case.environment = serde_json::json!({"builtin": "ninety_degree_turn", "speed_kmh": 50.0});
    let case = &case;
    let trace = recovery::simulate_case(case);
    let how = tdsteer::model::scenario::export::LogExport {
        rate_hz: 100.0,
        timing: tdsteer::model::fitting::SteeringTiming::Measured,
        accelerations: false,
        noise_deg: 0.0,
        jitter: 0.0,
        seed: 1,
    };
    let log = tdsteer::model::scenario::export::export_log(&trace, &how).expect("a valid log");
    let mut csv = String::from("t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle\n");
    for i in 0..log.len() {
        let s = log.sample(i);
        csv.push_str(&format!(
            "{:.4},{:.6},{:.6},{:.8},{:.6},{:.6},{:.8},{:.8}\n",
            s.t, s.x, s.y, s.yaw, s.vx, s.vy, s.yaw_rate, s.steering_wheel_angle
        ));
    }
    std::fs::create_dir_all(dir).expect("the directory");
    std::fs::write(format!("{dir}/log.csv"), csv).expect("written");
    let env = serde_json::to_string_pretty(&case.environment).expect("JSON");
    std::fs::write(format!("{dir}/environment.json"), env + "\n").expect("written");
}

/// The size of an unstated vehicle: Table 4's driver 3 (the preset) at 60 km/h logged on a
/// car with steering ratio
/// 14 (otherwise the sedan), fitted once with the environment stating that car and once
/// stating none (the default sedan, ratio 16).
pub fn vehicle_pair() {
    let mut case = recovery::cases().swap_remove(2);
    let logged_on = serde_json::json!({"builtin": "ninety_degree_turn", "speed_kmh": 60.0,
                                       "vehicle": {"steering_ratio": 14.0}});
    let sedan = case.environment.clone();
    case.environment = logged_on;
    let trace = recovery::simulate_case(&case);
    for (label, env_spec) in [
        ("stated (ratio 14)", case.environment.clone()),
        ("none stated (sedan, 16)", sedan),
    ] {
        let env = recovery::environment(&recovery::Case {
            environment: env_spec,
            ..case.clone()
        });
        match recovery::fit_variant(&env, &trace, Variant::Complete, TimingChoice::Auto) {
            Ok(f) => {
                let (k, td, _) = recovery::errors(&f.result.parameters, &case.driver);
                println!(
                    "vehicle {label}: K_sen {:.4} ({:+.2}%), TD_min {:.4} ({:+.4})",
                    f.result.parameters.sensitivity_gain,
                    100.0 * k,
                    f.result.parameters.min_difficulty,
                    td
                );
            }
            Err(e) => println!("vehicle {label}: failed: {e}"),
        }
    }
}

fn main() {
    if let Ok(dir) = std::env::var("TDSTEER_WRITE_EXAMPLE") {
        write_example(&dir);
        return;
    }
    if std::env::var("TDSTEER_VEHICLE_PAIR").is_ok() {
        vehicle_pair();
        return;
    }
    // `cargo bench` passes `--bench`; a name filter selects cases.
    print_matrix(std::env::args().skip(1).find(|a| !a.starts_with('-')));
}

/// Print the matrix, the cases whose name contains `filter` (all for `None`).
pub fn print_matrix(filter: Option<String>) {
    println!(
        "| case | log | timing | accelerations | K_sen | err | TD_min | err | rate °/s | err | T_p s (truth) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for case in recovery::cases() {
        if filter
            .as_ref()
            .is_some_and(|f| !case.name.contains(f.as_str()))
        {
            continue;
        }
        let env = recovery::environment(&case);
        let trace = recovery::simulate_case(&case);
        let truth = case.driver;
        let mut noisy = Vec::new();
        let variants = [
            Variant::Complete,
            Variant::NoAccelerations,
            Variant::Measured,
            Variant::Noisy100Hz(1),
            Variant::Noisy100Hz(2),
            Variant::Noisy100Hz(3),
            Variant::Noisy100Hz(4),
            Variant::Noisy100Hz(5),
        ];
        for v in variants {
            match recovery::fit_variant(&env, &trace, v, TimingChoice::Auto) {
                Ok(f) => {
                    let p = f.result.parameters;
                    let (k, td, rate) = recovery::errors(&p, &truth);
                    if matches!(v, Variant::Noisy100Hz(_)) {
                        noisy.push((k, td));
                    }
                    println!(
                        "| {} | {} | {:?} | {:?} | {:.4} | {:+.2}% | {:.4} | {:+.4} | {} | {} | {:.3} ({:.2}) |",
                        case.name,
                        v.name(),
                        f.timing,
                        f.preparation[0].accelerations,
                        p.sensitivity_gain,
                        100.0 * k,
                        p.min_difficulty,
                        td,
                        p.max_steering_wheel_rate
                            .map_or("none".to_owned(), |r| format!("{:.1}", r.to_degrees())),
                        rate.map_or("-".to_owned(), |r| format!("{:+.2}%", 100.0 * r)),
                        p.preview_time,
                        truth.preview_time,
                    );
                }
                Err(e) => println!("| {} | {} | failed: {e} |", case.name, v.name()),
            }
        }
        if !noisy.is_empty() {
            let n = noisy.len() as f64;
            let rms_k = (noisy.iter().map(|(k, _)| k * k).sum::<f64>() / n).sqrt();
            let rms_td = (noisy.iter().map(|(_, t)| t * t).sum::<f64>() / n).sqrt();
            let worst_k = noisy.iter().map(|(k, _)| k.abs()).fold(0.0, f64::max);
            let worst_td = noisy.iter().map(|(_, t)| t.abs()).fold(0.0, f64::max);
            println!(
                "| {} | 100 Hz noisy, {} seeds | | | RMS | {:.2}% (worst {:.2}%) | RMS | {:.4} (worst {:.4}) | | | |",
                case.name,
                noisy.len(),
                100.0 * rms_k,
                100.0 * worst_k,
                rms_td,
                worst_td
            );
        }
    }
}

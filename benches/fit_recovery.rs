//! Issue 13's recovery matrix: every case of `tdsteer::fit::recovery` logged four ways (the
//! noisy 100 Hz log over five seeds), fitted back under `steering_timing: auto`, printed as
//! a table with the K_sen, TD_min and rate errors and the seed RMS. Not a timing benchmark:
//! `cargo bench --bench fit_recovery` prints the figures docs/fidelity.md records.

use tdsteer::fit::recovery::{self, Variant};
use tdsteer::model::fitting::TimingChoice;

fn main() {
    // `cargo bench` passes `--bench`; a name filter selects cases.
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    println!(
        "| case | log | timing | accelerations | K_sen | err | TD_min | err | rate °/s | err |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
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
                        "| {} | {} | {:?} | {:?} | {:.4} | {:+.2}% | {:.4} | {:+.4} | {} | {} |",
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
                "| {} | 100 Hz noisy, {} seeds | | | RMS | {:.2}% (worst {:.2}%) | RMS | {:.4} (worst {:.4}) | | |",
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

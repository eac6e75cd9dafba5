//! The generator of the 10,000 s log (`benches/long_drive.rs`) from the warm test binary,
//! and a check of its road: no self-crossing (x grows along it), within the spec's bounds.

#[path = "../../benches/long_drive.rs"]
#[allow(dead_code)]
mod generator;

#[test]
fn the_long_road_never_turns_back_and_fits_the_spec_bounds() {
    let (left, right) = generator::road(7);
    for edge in [&left, &right] {
        assert!(
            edge.len() >= 2 && edge.len() <= 10_000,
            "{} points",
            edge.len()
        );
        assert!(
            edge.windows(2).all(|w| w[1][0] > w[0][0]),
            "x grows along the road"
        );
    }
    // Long enough for the drive at its speed.
    let x_end = left.last().map_or(0.0, |p| p[0]);
    let needed = generator::DURATION * generator::SPEED_KMH / 3.6;
    assert!(x_end > 0.25 * needed, "{x_end} m");
    let env = generator::environment(7);
    tdsteer::model::scenario::ScenarioSpec::from_value(env)
        .and_then(|s| s.resolve())
        .expect("the environment is a valid custom scene");
}

#[test]
#[ignore = "writes the 1,000,000-row log: TDSTEER_LONG_DRIVE_DIR=DIR cargo test --release --test it long_drive::write -- --ignored --nocapture"]
fn write() {
    let dir =
        std::env::var("TDSTEER_LONG_DRIVE_DIR").unwrap_or_else(|_| "target/long_drive".into());
    let rows = generator::write(&dir, 7);
    assert!(rows >= 1_000_000, "{rows} rows");
}

//! The paper's model, pure: no async, no I/O, nothing of HTTP or SQL.
//!
//! Section 2 of Mozaffari & Nahvi lives in [`geometry`] (collision points, §2.2, eqs. 7–14),
//! [`task_difficulty`] (demand, capability, difficulty, eqs. 1–11 and 30), [`bicycle`] (the
//! planar model behind the gain, eqs. 20–21 and 34–44), [`steering`] (the gain and the
//! combination of sides, eqs. 31–33, 45–49) and [`snapshot`] (one evaluation of a scene).
//! The 14-DOF plant is [`vehicle`], the closed loop and the paper's scenarios [`scenario`],
//! Road-edge preview (issue 12) is [`preview`],
//! and the estimation of human parameters from logs (§4, eqs. 50–54) [`fitting`].

pub mod assess;
pub mod bicycle;
pub mod fitting;
pub mod geometry;
pub mod input;
pub mod plant;
pub mod preview;
pub mod scenario;
pub mod single_track;
pub mod snapshot;
pub mod steering;
pub mod task_difficulty;
pub mod types;
pub mod vehicle;

/// Version of the model, stored with every evaluation and run for provenance. The suffix
/// names the model revision within a crate version: `r2` (issue 12) adds the road-edge
/// preview time, the driver presets and the 90° turn's declared preview (answers with
/// T_p = 0 are those of r1).
pub const MODEL_VERSION: &str = concat!("tdsteer-model/", env!("CARGO_PKG_VERSION"), "+r2");

//! Scenarios and the closed loop: the spec format, the paper's built-in scenarios, obstacle
//! trajectories, the simulation, its results, Table 1 and parameter grids. Pure.

pub mod builtins;
pub mod export;
pub mod grid;
pub mod point;
pub mod replay;
pub mod results;
pub mod simulate;
pub mod spec;
pub mod table1;
pub mod trajectory;

pub use builtins::{Builtin, BuiltinInfo, list_builtins};
pub use replay::ScenarioEnvironment;
pub use results::{Collision, RunResult, Summary, Trace};
pub use simulate::{build_plant, run, simulate};
pub use spec::{FieldError, PlantKind, ResolvedScenario, ScenarioError, ScenarioSpec};
pub use table1::{SpeedScan, max_speed_scan};

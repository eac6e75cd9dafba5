//! What a run produces: the summary (summary.json) and the trace (trace.csv).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::spec::ResolvedScenario;

/// The first collision of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collision {
    /// Simulated time, s.
    pub time: f64,
    /// Id of the obstacle or road edge hit.
    pub object: String,
}

/// The summary of a run, with its provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Whether the ego hit anything.
    pub collided: bool,
    /// The first collision, if any (the run stops there).
    pub collision: Option<Collision>,
    /// Smallest distance between the ego and each object over the run, m (0 on contact).
    pub min_clearance: BTreeMap<String, f64>,
    /// Largest task difficulty TD (eq. 30) of any object, 1/s.
    pub max_task_difficulty: f64,
    /// Largest steering-wheel angle magnitude, rad.
    pub max_steering_wheel_angle: f64,
    /// Largest steering-wheel rate magnitude, rad/s (for the driver, |Δδ|·ratio / T_s).
    pub max_steering_wheel_rate: f64,
    /// Largest lateral (body y) acceleration magnitude, m/s².
    pub max_lateral_acceleration: f64,
    /// Largest tire slip-angle magnitude, rad.
    pub max_slip_angle: f64,
    /// Time simulated, s (the collision time when one stopped the run).
    pub final_time: f64,
    /// Ego footprint length, m.
    pub ego_length: f64,
    /// Ego footprint width, m.
    pub ego_width: f64,
    /// [`crate::model::MODEL_VERSION`].
    pub model_version: String,
    /// The scenario with every default filled.
    pub scenario: ResolvedScenario,
}

/// A columnar trace: named columns of equal length.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Column names.
    pub columns: Vec<String>,
    /// One vector per column.
    pub data: Vec<Vec<f64>>,
}

impl Trace {
    /// An empty trace with these columns.
    pub fn new(columns: Vec<String>) -> Self {
        let data = vec![Vec::new(); columns.len()];
        Self { columns, data }
    }

    /// Append one row; `row` must have one value per column.
    pub fn push_row(&mut self, row: &[f64]) {
        debug_assert_eq!(row.len(), self.columns.len());
        for (col, v) in self.data.iter_mut().zip(row) {
            col.push(*v);
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.data.first().map_or(0, Vec::len)
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns
            .iter()
            .position(|c| c == name)
            .map(|i| self.data[i].as_slice())
    }

    /// The last value of column `name`.
    pub fn last(&self, name: &str) -> Option<f64> {
        self.column(name).and_then(|c| c.last().copied())
    }

    /// The trace as CSV text: a header of the column names, then one line per row.
    pub fn to_csv(&self) -> String {
        let mut out = String::with_capacity(self.len() * self.columns.len() * 12 + 256);
        out.push_str(&self.columns.join(","));
        out.push('\n');
        for r in 0..self.len() {
            for (i, col) in self.data.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_number(&mut out, col[r]);
            }
            out.push('\n');
        }
        out
    }
}

/// Shortest round-trip decimal; scientific notation outside [1e-4, 1e15).
fn write_number(out: &mut String, v: f64) {
    use std::fmt::Write;
    let a = v.abs();
    // Writing to a String cannot fail.
    let _ = if v == 0.0 || (1e-4..1e15).contains(&a) {
        write!(out, "{v}")
    } else {
        write!(out, "{v:e}")
    };
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// The summary.
    pub summary: Summary,
    /// One row per driver step (or per `trace_step`).
    pub trace: Trace,
}

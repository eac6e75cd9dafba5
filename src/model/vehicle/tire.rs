//! The tire: Pacejka's magic formula with combined slip by the similarity method.
//!
//! Pure slip follows the magic formula F = D·sin(C·atan(B·x − E·(B·x − atan(B·x)))) with
//! the peak D = μ·F_z and B·C·D equal to the slip stiffness (K_x for the slip ratio κ, K_y
//! for the lateral slip tan α).
//!
//! Combined slip uses the similarity method (Pacejka, *Tire and Vehicle Dynamics*, ch. 4,
//! the normalised-slip variant): each slip is scaled by its stiffness over the peak force,
//! s_x = K_x·κ/(μ·F_z) and s_y = K_y·tan α/(μ·F_z), so a unit of either is worth the same
//! force in the linear range; the resultant s = |(s_x, s_y)| goes through one normalised
//! magic formula f(s) with f'(0) = 1 and peak 1, and the force points along the slip vector:
//! (F_x, F_y) = μ·F_z·f(s)·(s_x, s_y)/s. The shape C and curvature E blend the longitudinal
//! and lateral ones by the direction of slip (weights s_x²/s², s_y²/s²), so pure slip in
//! either direction recovers its own curve exactly.
//!
//! Why this method rather than MF 5.2's weighting functions or Dugoff: it needs no more
//! coefficients than pure slip (CommonRoad's combined-slip coefficients belong to a full
//! MF 5.2 set this model does not carry: load and camber terms), the resultant never exceeds
//! μ·F_z (a friction circle, so the lateral force saturates at the friction limit as in the
//! paper's Fig. 14, and a driven or braked tire loses side force), and it is smooth in both
//! slips, with a closed-form ∂F_x/∂κ for the wheel-spin integrator. Dugoff's model is
//! linear up to saturation and has no peak.

/// The coefficients of one tire (the front or the rear pair).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireCoefficients {
    /// Friction coefficient μ: the peak of |F|/F_z.
    pub friction: f64,
    /// Longitudinal slip stiffness per unit load, K_x/F_z.
    pub slip_stiffness_per_load: f64,
    /// Cornering stiffness per unit load at vanishing load, c_α0, 1/rad.
    pub cornering_stiffness_per_load: f64,
    /// Load scale F_zs of the cornering stiffness, N.
    pub cornering_load_scale: f64,
    /// Shape factor C of the longitudinal force.
    pub shape_longitudinal: f64,
    /// Curvature factor E of the longitudinal force.
    pub curvature_longitudinal: f64,
    /// Shape factor C of the lateral force.
    pub shape_lateral: f64,
    /// Curvature factor E of the lateral force.
    pub curvature_lateral: f64,
}

/// The forces of one tire in its own frame (x along the wheel's heading, y to its left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireForces {
    /// Longitudinal force F_x, N (positive forward, when the wheel spins faster than it rolls).
    pub longitudinal: f64,
    /// Lateral force F_y, N (positive to the left, for a positive slip angle).
    pub lateral: f64,
    /// ∂F_x/∂κ at the given slips, N per unit slip ratio (for the implicit wheel-spin step).
    pub longitudinal_slope: f64,
}

/// Cornering stiffness K_y = ∂F_y/∂α at α = 0, κ = 0 of one tire under load F_z, N/rad:
/// K_y = c_α0·F_z/(1 + (F_z/F_zs)²), a stiffness that grows ever more slowly with load.
pub fn cornering_stiffness(c: &TireCoefficients, normal_load: f64) -> f64 {
    normal_load * cornering_stiffness_per_load(c, normal_load)
}

/// K_y/F_z, written without dividing by F_z so that it stays finite when a wheel lifts.
#[inline]
fn cornering_stiffness_per_load(c: &TireCoefficients, normal_load: f64) -> f64 {
    let x = normal_load / c.cornering_load_scale;
    c.cornering_stiffness_per_load / (1.0 + x * x)
}

/// Forces of one tire under normal load F_z ≥ 0 at slip ratio κ and lateral slip tan α.
///
/// Pure slip: F_x = μ·F_z·f(K_x·κ/(μ·F_z)) and F_y = μ·F_z·f(K_y·tan α/(μ·F_z)), f the
/// normalised magic formula (B = 1/C so that f'(0) = 1). Combined slip: see the module.
#[inline]
pub fn forces(
    c: &TireCoefficients,
    normal_load: f64,
    slip_ratio: f64,
    tan_slip: f64,
) -> TireForces {
    let fz = normal_load.max(0.0);
    let kx = c.slip_stiffness_per_load;
    let ky = cornering_stiffness_per_load(c, fz);
    // Normalised slips; μ·F_z cancels against the stiffness's F_z, so no division by F_z.
    let sx = kx * slip_ratio / c.friction;
    let sy = ky * tan_slip / c.friction;
    let s2 = sx * sx + sy * sy;
    if s2 < 1e-24 {
        // Linear range at zero slip: f(s)/s → 1.
        return TireForces {
            longitudinal: kx * fz * slip_ratio,
            lateral: ky * fz * tan_slip,
            longitudinal_slope: kx * fz,
        };
    }
    let s = s2.sqrt();
    let wx = sx * sx / s2;
    let wy = 1.0 - wx;
    let shape = wx * c.shape_longitudinal + wy * c.shape_lateral;
    let curvature = wx * c.curvature_longitudinal + wy * c.curvature_lateral;
    let b = 1.0 / shape;
    let bs = b * s;
    let atan_bs = bs.atan();
    let phi = bs - curvature * (bs - atan_bs);
    let (sin_c, cos_c) = (shape * phi.atan()).sin_cos();
    let f = sin_c;
    // g = f(s)/s, so that F = μ·F_z·g·(s_x, s_y).
    let g = f / s;
    let peak = c.friction * fz;
    // ∂F_x/∂s_x = μF_z·(g + s_x·g'(s)·∂s/∂s_x) with ∂s/∂s_x = s_x/s and
    // g' = (f'·s − f)/s², f' = cos(C·atan φ)·C/(1 + φ²)·φ', φ' = B·(1 − E + E/(1 + B²s²)).
    // The blend weights' own dependence on s_x is left out: the slope only conditions the
    // implicit wheel-spin step (any slope keeps the integrator's order, see `integrator`).
    let dphi = b * (1.0 - curvature + curvature / (1.0 + bs * bs));
    let df = cos_c * shape / (1.0 + phi * phi) * dphi;
    let dg = (df * s - f) / s2;
    let dfx_dsx = peak * (g + sx * sx / s * dg);
    TireForces {
        longitudinal: peak * g * sx,
        lateral: peak * g * sy,
        longitudinal_slope: dfx_dsx * kx / c.friction,
    }
}

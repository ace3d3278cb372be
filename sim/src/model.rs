//! The planar quadrotor: x (m), altitude y (m, up), pitch θ (rad).
//!
//! ```text
//! ẍ = F sin θ / m,   ÿ = F cos θ / m − g,   θ̈ = M / J
//! ```
//! θ = 0 is level; positive θ tilts the thrust toward +x. Rotor thrusts u₁, u₂
//! give `F = u₁ + u₂`, `M = (L/2)(u₁ − u₂)`. See `docs/CONVENTIONS.md`.

use nalgebra::{SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};

/// `[x, y, θ, ẋ, ẏ, θ̇]` in m, m, rad, m/s, m/s, rad/s.
pub type State = SVector<f64, 6>;

/// Indices into [`State`].
pub mod idx {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const THETA: usize = 2;
    pub const VX: usize = 3;
    pub const VY: usize = 4;
    pub const OMEGA: usize = 5;
}

/// Collective thrust `F` (N) and pitch torque `M` (N·m).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Input {
    pub thrust: f64,
    pub torque: f64,
}

impl Input {
    pub const ZERO: Input = Input { thrust: 0.0, torque: 0.0 };
    pub fn new(thrust: f64, torque: f64) -> Self {
        Self { thrust, torque }
    }
    pub fn as_vector(&self) -> Vector2<f64> {
        Vector2::new(self.thrust, self.torque)
    }
}

/// Thrust of each rotor (N): `u₁ > u₂` increases θ (tilts the thrust toward
/// +x). On a vehicle facing +x (north) rotor 1 is the back rotor: pushing
/// harder behind drops the nose, which is +θ (see [`crate::motors`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RotorThrusts {
    pub u1: f64,
    pub u2: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    #[error("model parameter `{field}` must be finite and > 0 (got {value})")]
    NotPositive { field: &'static str, value: f64 },
}

/// Physical parameters; defaults are the paper's (m = 1 kg, J = 0.25 kg·m², …).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanarParams {
    /// Mass (kg).
    pub mass: f64,
    /// Pitch inertia J (kg·m²).
    pub inertia: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Collective thrust limit F_MAX (N).
    pub thrust_max: f64,
    /// Torque limit M_MAX (N·m).
    pub torque_max: f64,
    /// Distance between the two rotors L (m).
    pub arm_length: f64,
    /// Per-rotor thrust limit (N); rotor limits are only enforced by the
    /// controller when `rotor_limits` is set in its config.
    pub rotor_thrust_max: f64,
}

impl Default for PlanarParams {
    fn default() -> Self {
        Self {
            mass: 1.0,
            inertia: 0.25,
            gravity: 9.81,
            thrust_max: 40.0,
            torque_max: 20.0,
            arm_length: 0.5,
            rotor_thrust_max: 20.0,
        }
    }
}

impl PlanarParams {
    /// Refuse non-physical parameters, naming the field.
    pub fn validate(&self) -> Result<(), ModelError> {
        for (field, value) in [
            ("mass", self.mass),
            ("inertia", self.inertia),
            ("gravity", self.gravity),
            ("thrust_max", self.thrust_max),
            ("torque_max", self.torque_max),
            ("arm_length", self.arm_length),
            ("rotor_thrust_max", self.rotor_thrust_max),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ModelError::NotPositive { field, value });
            }
        }
        Ok(())
    }

    /// Hover thrust m g (N).
    pub fn hover_thrust(&self) -> f64 {
        self.mass * self.gravity
    }

    /// `(F, M)` from rotor thrusts.
    pub fn mix(&self, r: RotorThrusts) -> Input {
        Input::new(r.u1 + r.u2, 0.5 * self.arm_length * (r.u1 - r.u2))
    }

    /// Rotor thrusts from `(F, M)` (the inverse of [`Self::mix`]).
    pub fn unmix(&self, u: Input) -> RotorThrusts {
        let d = u.torque / self.arm_length; // (u1 - u2) / 2
        RotorThrusts { u1: 0.5 * u.thrust + d, u2: 0.5 * u.thrust - d }
    }
}

/// Anything with dynamics `ẋ = F(x)`, integrated by [`crate::integrate`].
pub trait Plant<const N: usize> {
    fn deriv(&self, x: &SVector<f64, N>) -> SVector<f64, N>;
}

impl PlanarParams {
    /// Drift `f(x)`.
    pub fn drift(&self, x: &State) -> State {
        State::new(x[3], x[4], x[5], 0.0, -self.gravity, 0.0)
    }

    /// Input matrix `g(x)` for `u = [F, M]`.
    pub fn input_matrix(&self, x: &State) -> SMatrix<f64, 6, 2> {
        let (s, c) = x[2].sin_cos();
        let mut g = SMatrix::<f64, 6, 2>::zeros();
        g[(3, 0)] = s / self.mass;
        g[(4, 0)] = c / self.mass;
        g[(5, 1)] = 1.0 / self.inertia;
        g
    }

    /// `ẋ = f(x) + g(x) u + external force/torque` written out (fast path).
    #[inline]
    pub fn deriv(&self, x: &State, u: Input, ext: &External) -> State {
        let (s, c) = x[2].sin_cos();
        State::new(
            x[3],
            x[4],
            x[5],
            (u.thrust * s + ext.force_x) / self.mass,
            (u.thrust * c + ext.force_y) / self.mass - self.gravity,
            (u.torque + ext.torque) / self.inertia,
        )
    }
}

/// External force (N, planar frame) and torque (N·m) acting on the body.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct External {
    pub force_x: f64,
    pub force_y: f64,
    pub torque: f64,
}

/// The closed system `ẋ = f(x) + g(x)u + ext` with `u` held: what one
/// integrator step sees.
pub struct Held<'a> {
    pub params: &'a PlanarParams,
    pub input: Input,
    pub external: External,
}

impl Plant<6> for Held<'_> {
    #[inline]
    fn deriv(&self, x: &State) -> State {
        self.params.deriv(x, self.input, &self.external)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_is_an_equilibrium() {
        let p = PlanarParams::default();
        let x = State::new(3.0, 7.0, 0.0, 0.0, 0.0, 0.0);
        let d = p.deriv(&x, Input::new(p.hover_thrust(), 0.0), &External::default());
        assert!(d.norm() < 1e-12, "{d}");
    }

    #[test]
    fn control_affine_form_matches_dynamics() {
        let p = PlanarParams::default();
        let x = State::new(1.0, 2.0, 0.3, -0.5, 0.7, 0.2);
        let u = Input::new(12.0, -1.5);
        let a = p.drift(&x) + p.input_matrix(&x) * u.as_vector();
        let b = p.deriv(&x, u, &External::default());
        assert!((a - b).norm() < 1e-14);
    }

    #[test]
    fn signs_of_inputs_are_pinned() {
        let p = PlanarParams::default();
        let level = State::zeros();
        let tilted = State::new(0.0, 0.0, 0.2, 0.0, 0.0, 0.0);
        let f = p.hover_thrust();
        // positive θ with thrust accelerates toward +x
        assert!(p.deriv(&tilted, Input::new(f, 0.0), &External::default())[3] > 0.0);
        // more than hover thrust climbs
        assert!(p.deriv(&level, Input::new(f + 1.0, 0.0), &External::default())[4] > 0.0);
        // positive torque increases θ̇
        assert!(p.deriv(&level, Input::new(f, 1.0), &External::default())[5] > 0.0);
        // rotor 1 stronger → positive torque
        let m = p.mix(RotorThrusts { u1: 6.0, u2: 4.0 });
        assert!(m.torque > 0.0 && (m.thrust - 10.0).abs() < 1e-15);
        let r = p.unmix(m);
        assert!((r.u1 - 6.0).abs() < 1e-12 && (r.u2 - 4.0).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_field() {
        let p = PlanarParams { inertia: 0.0, ..Default::default() };
        assert_eq!(p.validate(), Err(ModelError::NotPositive { field: "inertia", value: 0.0 }));
    }
}

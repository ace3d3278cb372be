//! PX4's motors for the planar vehicle, with PX4's parameters: rotors on
//! the body's x axis (CA_ROTORn_PX, m, forward positive: north when level),
//! each giving the thrust `CT · rel(u)` for its normalised output u in
//! [0, 1] (CA_ROTORn_CT, N at full output), `rel(u) = f·u² + (1 − f)·u`
//! (THR_MDL_FAC f, inverted exactly). Pure.
//!
//! Signs (docs/CONVENTIONS.md): a rotor ahead of the centre lifts the nose
//! (FRD pitch up), which tilts the thrust away from +x: the planar torque
//! is `M = −Σ PX_i · T_i`. The planar model's rotor 1 (`u₁`, which
//! increases θ) is the back group, rotor 2 the front group.
//!
//! The controller's thrust polygon is its two rotors' (`0 ≤ u₁, u₂ ≤
//! rotor_thrust_max`, L apart): a layout is flown when it is that polygon,
//! i.e. its rotors form a front group and a back group at the same
//! distance from the centre with the same total CT (two rotors; four as a
//! front pair and a back pair, as a quadrotor X seen from the side). Other
//! layouts are refused, naming why.

use crate::model::{Input, PlanarParams, RotorThrusts};
use serde::{Deserialize, Serialize};

/// The most rotors a layout has (CA_ROTOR0 … CA_ROTOR3).
pub const MAX_ROTORS: usize = 4;

/// The rotors and the thrust curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorLayout {
    /// CA_ROTOR_COUNT.
    pub count: usize,
    /// CA_ROTORn_PX (m): position along the body's x axis, forward positive.
    pub px: [f64; MAX_ROTORS],
    /// CA_ROTORn_CT (N): thrust at full output.
    pub ct: [f64; MAX_ROTORS],
    /// THR_MDL_FAC: 0 linear, 1 quadratic in the output.
    pub thr_mdl_fac: f64,
}

impl Default for MotorLayout {
    fn default() -> Self {
        Self::two_rotor(&PlanarParams::default())
    }
}

/// Why a layout cannot be flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    #[error("CA_ROTOR_COUNT {0}: 2 to {MAX_ROTORS} rotors")]
    Count(usize),
    #[error("CA_ROTOR{0}_CT {1}: must be a thrust > 0 N")]
    Ct(usize, f64),
    #[error("CA_ROTOR{0}_PX {1}: must be ahead of or behind the centre (a finite, non-zero x)")]
    Px(usize, f64),
    #[error("THR_MDL_FAC {0}: must be in 0 … 1")]
    Curve(f64),
    #[error("the rotors must form a front group and a back group at the same distance from the centre with the same total CT (front {front_px} m / {front_ct} N, back {back_px} m / {back_ct} N): the controller's polygon is two rotors'")]
    Asymmetric { front_px: f64, front_ct: f64, back_px: f64, back_ct: f64 },
}

impl MotorLayout {
    /// Two rotors L apart, each of the model's per-rotor limit: the
    /// model's own polygon.
    pub fn two_rotor(p: &PlanarParams) -> Self {
        let h = 0.5 * p.arm_length;
        Self {
            count: 2,
            px: [h, -h, 0.0, 0.0],
            ct: [p.rotor_thrust_max, p.rotor_thrust_max, 0.0, 0.0],
            thr_mdl_fac: 0.0,
        }
    }

    /// A quadrotor X seen from the side: rotors 0, 1 the front pair, 2, 3
    /// the back pair, each half the model's per-rotor limit (the same
    /// polygon as [`MotorLayout::two_rotor`]).
    pub fn four_rotor(p: &PlanarParams) -> Self {
        let (h, t) = (0.5 * p.arm_length, 0.5 * p.rotor_thrust_max);
        Self { count: 4, px: [h, h, -h, -h], ct: [t; 4], thr_mdl_fac: 0.0 }
    }

    /// The rotors in use.
    pub fn rotors(&self) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
        (0..self.count.min(MAX_ROTORS)).map(|i| (i, self.px[i], self.ct[i]))
    }

    /// The layout as the planar model's two rotors: (L, the per-rotor
    /// limit), or why it cannot be.
    pub fn planar(&self) -> Result<(f64, f64), LayoutError> {
        if !(2..=MAX_ROTORS).contains(&self.count) {
            return Err(LayoutError::Count(self.count));
        }
        if !(0.0..=1.0).contains(&self.thr_mdl_fac) {
            return Err(LayoutError::Curve(self.thr_mdl_fac));
        }
        let (mut front, mut back) = ((f64::NAN, 0.0), (f64::NAN, 0.0));
        let mut same = true;
        for (i, px, ct) in self.rotors() {
            if !(ct.is_finite() && ct > 0.0) {
                return Err(LayoutError::Ct(i, ct));
            }
            if !(px.is_finite() && px != 0.0) {
                return Err(LayoutError::Px(i, px));
            }
            let g = if px > 0.0 { &mut front } else { &mut back };
            if g.0.is_nan() {
                g.0 = px;
            }
            same &= (g.0 - px).abs() <= 1e-9 * px.abs();
            g.1 += ct;
        }
        let sym = same
            && front.1 > 0.0
            && back.1 > 0.0
            && (front.0 + back.0).abs() <= 1e-9 * front.0.abs()
            && (front.1 - back.1).abs() <= 1e-9 * front.1;
        if !sym {
            return Err(LayoutError::Asymmetric {
                front_px: front.0,
                front_ct: front.1,
                back_px: back.0,
                back_ct: back.1,
            });
        }
        Ok((2.0 * front.0, front.1))
    }

    /// The model with this layout's arm and per-rotor limit (its other
    /// numbers kept).
    pub fn model(&self, p: &PlanarParams) -> Result<PlanarParams, LayoutError> {
        let (l, t) = self.planar()?;
        Ok(PlanarParams { arm_length: l, rotor_thrust_max: t, ..*p })
    }

    /// `rel(u) = f·u² + (1 − f)·u` for an output u (clamped to [0, 1]; NaN is 0).
    pub fn rel_thrust(&self, u: f64) -> f64 {
        let u = if u.is_finite() { u.clamp(0.0, 1.0) } else { 0.0 };
        let f = self.thr_mdl_fac;
        f * u * u + (1.0 - f) * u
    }

    /// The output giving relative thrust `r` (clamped to [0, 1]): the exact
    /// inverse of [`MotorLayout::rel_thrust`].
    pub fn output_for(&self, r: f64) -> f64 {
        let r = if r.is_finite() { r.clamp(0.0, 1.0) } else { 0.0 };
        let f = self.thr_mdl_fac;
        if f <= 1e-12 || r == 0.0 {
            return r;
        }
        // f u² + (1 − f) u − r = 0, the root in [0, 1], in the form that
        // does not cancel for small f
        let b = 1.0 - f;
        (2.0 * r / (b + (b * b + 4.0 * f * r).sqrt())).clamp(0.0, 1.0)
    }

    /// Each rotor's thrust for the planar model's two rotors `r`: the back
    /// group gives `u₁`, the front `u₂`, split within a group by CT.
    pub fn thrusts(&self, r: RotorThrusts) -> [f64; MAX_ROTORS] {
        let (mut front, mut back) = (0.0, 0.0);
        for (_, px, ct) in self.rotors() {
            *if px > 0.0 { &mut front } else { &mut back } += ct;
        }
        let mut t = [0.0; MAX_ROTORS];
        for (i, px, ct) in self.rotors() {
            let (share, total) = if px > 0.0 { (r.u2, front) } else { (r.u1, back) };
            t[i] = if total > 0.0 { share * ct / total } else { 0.0 };
        }
        t
    }

    /// The normalised motor outputs (HIL_ACTUATOR_CONTROLS' controls) for
    /// the input `u` of the model `p`: 0 for every slot past the rotors,
    /// each in [0, 1], never NaN.
    pub fn outputs(&self, u: Input, p: &PlanarParams) -> [f32; 16] {
        let t = self.thrusts(p.unmix(u));
        let mut out = [0.0f32; 16];
        for (i, _, ct) in self.rotors() {
            let v = self.output_for(t[i] / ct) as f32;
            out[i] = if v.is_finite() { v } else { 0.0 };
        }
        out
    }

    /// The rotors' thrusts for the outputs `controls` (PX4's per-motor
    /// HIL_ACTUATOR_CONTROLS), grouped as the planar model's two rotors:
    /// what a plant applies. Outputs past the rotors are ignored; NaN is 0.
    pub fn rotor_thrusts_of(&self, controls: &[f32]) -> RotorThrusts {
        let (mut u1, mut u2) = (0.0, 0.0);
        for (i, px, ct) in self.rotors() {
            let t = ct * self.rel_thrust(controls.get(i).copied().unwrap_or(0.0) as f64);
            *if px > 0.0 { &mut u2 } else { &mut u1 } += t;
        }
        RotorThrusts { u1, u2 }
    }

    /// Thrust and torque of rotor thrusts `t`: `F = Σ T`, `M = −Σ PX · T`.
    pub fn input_of(&self, t: &[f64; MAX_ROTORS]) -> Input {
        let (mut f, mut m) = (0.0, 0.0);
        for (i, px, _) in self.rotors() {
            f += t[i];
            m -= px * t[i];
        }
        Input::new(f, m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_layout_is_the_models_polygon() {
        let p = PlanarParams::default();
        let l = MotorLayout::default();
        assert_eq!(l.planar(), Ok((p.arm_length, p.rotor_thrust_max)));
        assert_eq!(l.model(&p), Ok(p));
        // hover: both at m g / 2 / CT
        let out = l.outputs(Input::new(p.mass * p.gravity, 0.0), &p);
        assert!((out[0] as f64 - 0.24525).abs() < 1e-6 && out[0] == out[1] && out[2] == 0.0, "{out:?}");
        // positive planar torque (θ up, thrust toward north): the back rotor pushes harder
        let out = l.outputs(Input::new(20.0, 2.0), &p);
        assert!(out[1] > out[0], "{out:?}");
        let t = l.thrusts(p.unmix(Input::new(20.0, 2.0)));
        let back = l.input_of(&t);
        assert!((back.thrust - 20.0).abs() < 1e-12 && (back.torque - 2.0).abs() < 1e-12);
    }

    #[test]
    fn four_rotors_front_pair_back_pair_give_the_same_forces() {
        let p = PlanarParams::default();
        let (two, four) = (MotorLayout::two_rotor(&p), MotorLayout::four_rotor(&p));
        assert_eq!(four.planar(), two.planar());
        for u in [Input::new(9.81, 0.0), Input::new(26.0, -3.0), Input::new(12.0, 1.5)] {
            let o4 = four.outputs(u, &p);
            assert_eq!((o4[0], o4[2]), (o4[1], o4[3]), "pairs alike");
            // what a plant makes of them is the input again
            let r = four.rotor_thrusts_of(&o4);
            let back = p.mix(r);
            assert!((back.thrust - u.thrust).abs() < 1e-5 && (back.torque - u.torque).abs() < 1e-5, "{u:?} {back:?}");
            let r2 = two.rotor_thrusts_of(&two.outputs(u, &p));
            assert!((r2.u1 - r.u1).abs() < 1e-5 && (r2.u2 - r.u2).abs() < 1e-5, "two and four alike");
        }
    }

    #[test]
    fn the_thrust_curve_is_inverted_exactly() {
        for f in [0.0, 1e-9, 0.3, 0.7, 1.0] {
            let l = MotorLayout { thr_mdl_fac: f, ..Default::default() };
            for k in 0..=100 {
                let r = k as f64 / 100.0;
                let u = l.output_for(r);
                assert!((l.rel_thrust(u) - r).abs() < 1e-12, "f {f} r {r}: u {u}");
                assert!((0.0..=1.0).contains(&u));
            }
        }
        let l = MotorLayout { thr_mdl_fac: 1.0, ..Default::default() };
        assert!((l.output_for(0.25) - 0.5).abs() < 1e-12, "quadratic: half output, quarter thrust");
        // out of range and NaN never leave [0, 1]
        assert_eq!((l.output_for(f64::NAN), l.output_for(-1.0), l.output_for(7.0)), (0.0, 0.0, 1.0));
        assert_eq!(l.rel_thrust(f64::NAN), 0.0);
    }

    #[test]
    fn layouts_the_polygon_cannot_be_are_refused_by_name() {
        let p = PlanarParams::default();
        let mut l = MotorLayout::two_rotor(&p);
        l.px[1] = -0.3;
        assert!(matches!(l.planar(), Err(LayoutError::Asymmetric { .. })));
        let mut l = MotorLayout::two_rotor(&p);
        l.ct[0] = 25.0;
        assert!(matches!(l.planar(), Err(LayoutError::Asymmetric { .. })));
        let mut l = MotorLayout::two_rotor(&p);
        l.px[0] = 0.0;
        assert_eq!(l.planar(), Err(LayoutError::Px(0, 0.0)));
        let mut l = MotorLayout::two_rotor(&p);
        l.ct[1] = f64::NAN;
        assert!(matches!(l.planar(), Err(LayoutError::Ct(1, _))));
        l = MotorLayout { count: 5, ..MotorLayout::default() };
        assert_eq!(l.planar(), Err(LayoutError::Count(5)));
        l = MotorLayout { thr_mdl_fac: 1.5, ..MotorLayout::default() };
        assert_eq!(l.planar(), Err(LayoutError::Curve(1.5)));
        // outputs past the rotors never count
        let two = MotorLayout::default();
        let r = two.rotor_thrusts_of(&[0.5, 0.5, 1.0, 1.0, f32::NAN]);
        assert_eq!((r.u1, r.u2), (10.0, 10.0));
        let r = two.rotor_thrusts_of(&[f32::NAN, f32::INFINITY]);
        assert_eq!((r.u1, r.u2), (0.0, 0.0), "NaN and inf are 0");
    }
}

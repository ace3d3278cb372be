//! PX4's multicopter land detector (`MulticopterLandDetector.cpp`), for
//! the end of a landing: pure, on plant time. A descent is landed by what
//! the thrust does, not by where the estimate says the ground is: flown
//! from sensors the height estimate can be tens of centimetres off at the
//! ground (a barometer, a GNSS height after dead reckoning), and a
//! vehicle that stopped at its estimate of the ground hovered above it.
//!
//! Three stages, each held for a third of LNDMC_TRIG_TIME (1 s) before the
//! next is considered, as PX4's hystereses:
//!
//! - **ground contact**: a descent commanded, the thrust at most 30 % of
//!   the way from the least thrust to the hover thrust *or* the descent
//!   asked at 90 % of the land speed or more while the vehicle does not
//!   move down (PX4's `hit_ground`), no vertical movement (|v̂_y| ≤ LNDMC_Z_VEL_MAX,
//!   0.25 m/s; × 2.5 once maybe landed) and no horizontal movement
//!   (|v̂_x| ≤ LNDMC_XY_VEL_MAX, 1.5 m/s);
//! - **maybe landed**: ground contact held, the thrust at most 10 % of the
//!   way, not rotating (|θ̇| ≤ LNDMC_ROT_MAX, 20 °/s; × 2.5 once
//!   maybe landed);
//! - **landed**: maybe landed held.
//!
//! (PX4's fractions are of the range from MPC_THR_MIN to the hover
//! throttle; here from the least thrust the controller gives, its T_y
//! floor `controller.thrust_y_min`, to m·g.) Any condition failing drops
//! the stage at once.
//!
//! **Touched down** ([`LandDetector::touched_down`]) latches at the first
//! ground contact and holds until [`LandDetector::reset`]: the landing's
//! rotors idle from then on, whatever the stages do after. PX4 idles at
//! maybe landed and flies again when it drops; flown from sensors on
//! MuJoCo's contact the stage dropped now and then while idling (a bounce,
//! an estimate's correction), and the descent resumed against a
//! reference that had gone on below the ground tipped the vehicle over.
//! A vehicle idling on the ground stays there until the detector lands it
//! or a new command flies it.

/// PX4's LNDMC_* defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandParams {
    /// LNDMC_TRIG_TIME (s): the three stages together.
    pub trig_time: f64,
    /// LNDMC_Z_VEL_MAX (m/s).
    pub z_vel_max: f64,
    /// LNDMC_XY_VEL_MAX (m/s).
    pub xy_vel_max: f64,
    /// LNDMC_ROT_MAX (rad/s).
    pub rot_max: f64,
}

impl Default for LandParams {
    fn default() -> Self {
        Self { trig_time: 1.0, z_vel_max: 0.25, xy_vel_max: 1.5, rot_max: 20f64.to_radians() }
    }
}

/// One control step's view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandInputs {
    /// Plant time (s).
    pub t: f64,
    /// The thrust applied (N), the least the controller gives (N, its
    /// T_y floor: PX4's MPC_THR_MIN) and the hover thrust m·g (N).
    pub thrust: f64,
    pub min_thrust: f64,
    pub hover_thrust: f64,
    /// The estimate's velocity (m/s) and pitch rate (rad/s).
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
    /// A descent is commanded.
    pub descending: bool,
    /// The reference descends at 90 % of the land speed or more: with no
    /// vertical movement, the ground is in the way (PX4's `hit_ground`,
    /// `_in_descend`).
    pub descent_asked: bool,
}

/// A condition held since a time: true once held for `hold` seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Held {
    since: Option<f64>,
}

impl Held {
    fn update(&mut self, on: bool, t: f64, hold: f64) -> bool {
        if !on {
            self.since = None;
            return false;
        }
        let since = *self.since.get_or_insert(t);
        t - since >= hold
    }
}

/// The detector's state: the three stages.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LandDetector {
    pub params: LandParams,
    ground_contact: Held,
    maybe_landed: Held,
    landed: Held,
    state: LandStage,
    touched_down: bool,
}

/// How far the detector has got.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord)]
pub enum LandStage {
    #[default]
    Flying,
    GroundContact,
    MaybeLanded,
    Landed,
}

impl LandDetector {
    pub fn new(params: LandParams) -> Self {
        Self { params, ..Default::default() }
    }

    /// Forget the stages (a new descent, a disarm).
    pub fn reset(&mut self) {
        *self = Self::new(self.params);
    }

    pub fn stage(&self) -> LandStage {
        self.state
    }

    /// Ground contact was reached since the last reset (latched).
    pub fn touched_down(&self) -> bool {
        self.touched_down
    }

    /// One step; the stage reached. Non-finite inputs count as movement
    /// (never landed on them).
    pub fn update(&mut self, i: &LandInputs) -> LandStage {
        let p = self.params;
        let hold = p.trig_time / 3.0;
        let widen = if self.state >= LandStage::MaybeLanded { 2.5 } else { 1.0 };
        let finite = [i.thrust, i.min_thrust, i.hover_thrust, i.vx, i.vy, i.omega].iter().all(|v| v.is_finite());
        let low = |fraction: f64| i.thrust <= i.min_thrust + (i.hover_thrust - i.min_thrust) * fraction;
        let still = finite && i.vy.abs() <= p.z_vel_max * widen && i.vx.abs() <= p.xy_vel_max;
        // ground contact needs a commanded descent until maybe landed
        let descending = i.descending || self.state >= LandStage::MaybeLanded;
        let hit_ground = i.descending && i.descent_asked;
        let contact = still && descending && (low(0.3) || hit_ground);
        let gc = self.ground_contact.update(contact, i.t, hold);
        let quiet = finite && low(0.1) && i.omega.abs() <= p.rot_max * widen;
        let ml = self.maybe_landed.update(gc && quiet, i.t, hold);
        let landed = self.landed.update(ml, i.t, hold);
        self.touched_down |= gc;
        self.state = if landed {
            LandStage::Landed
        } else if ml {
            LandStage::MaybeLanded
        } else if gc {
            LandStage::GroundContact
        } else {
            LandStage::Flying
        };
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64, thrust: f64, vy: f64) -> LandInputs {
        LandInputs {
            t,
            thrust,
            min_thrust: 0.0,
            hover_thrust: 9.81,
            vx: 0.0,
            vy,
            omega: 0.0,
            descending: true,
            descent_asked: false,
        }
    }

    /// Thrust at zero and still: ground contact after 1/3 s, maybe landed
    /// after 2/3 s, landed after 1 s (LNDMC_TRIG_TIME), as PX4's stages.
    #[test]
    fn the_three_stages_take_the_trigger_time() {
        let first = |s: LandStage| {
            let mut d = LandDetector::new(LandParams::default());
            (0..200).map(|k| k as f64 * 0.01).find(|&t| d.update(&at(t, 0.0, 0.0)) >= s).unwrap()
        };
        assert!((first(LandStage::GroundContact) - 1.0 / 3.0).abs() < 0.011);
        assert!((first(LandStage::MaybeLanded) - 2.0 / 3.0).abs() < 0.021);
        assert!((first(LandStage::Landed) - 1.0).abs() < 0.031);
        // a thrust just above 30 % of the hover thrust is no ground contact
        let mut d = LandDetector::new(LandParams::default());
        assert!((0..300).all(|k| d.update(&at(k as f64 * 0.01, 0.31 * 9.81, 0.0)) == LandStage::Flying));
    }

    /// Hovering (the thrust holding the weight) is never landed, wherever
    /// the estimate puts the vehicle; nor is a fall (moving), nor a
    /// vehicle at low thrust not commanded down.
    #[test]
    fn hover_motion_and_no_descent_are_not_landed() {
        let mut d = LandDetector::new(LandParams::default());
        for k in 0..500 {
            assert_eq!(d.update(&at(k as f64 * 0.01, 9.81, 0.0)), LandStage::Flying);
        }
        for k in 500..1000 {
            assert_eq!(d.update(&at(k as f64 * 0.01, 0.0, -1.0)), LandStage::Flying, "falling");
        }
        for k in 1000..1500 {
            let i = LandInputs { descending: false, ..at(k as f64 * 0.01, 0.0, 0.0) };
            assert_eq!(d.update(&i), LandStage::Flying, "no descent commanded");
        }
        for k in 1500..2000 {
            let i = LandInputs { omega: 1.0, ..at(k as f64 * 0.01, 0.0, 0.0) };
            assert!(d.update(&i) <= LandStage::GroundContact, "rotating");
        }
        for k in 2000..2500 {
            let i = LandInputs { vy: f64::NAN, ..at(k as f64 * 0.01, 0.0, 0.0) };
            assert_eq!(d.update(&i), LandStage::Flying, "NaN");
        }
    }

    /// A thrust spike (a bounce) drops the stage at once; the stages start
    /// over.
    #[test]
    fn any_condition_failing_drops_the_stage() {
        let mut d = LandDetector::new(LandParams::default());
        for k in 0..80 {
            d.update(&at(k as f64 * 0.01, 0.0, 0.0));
        }
        assert_eq!(d.stage(), LandStage::MaybeLanded);
        // once maybe landed the vertical threshold is 2.5 × wider
        assert_eq!(d.update(&at(0.80, 0.0, 0.5)), LandStage::MaybeLanded);
        assert_eq!(d.update(&at(0.81, 5.0, 0.0)), LandStage::Flying);
        assert_eq!(d.update(&at(0.82, 0.0, 0.0)), LandStage::Flying);
    }

    /// Touched down latches at the first ground contact: a bounce that
    /// drops the stage does not clear it; a reset does.
    #[test]
    fn touched_down_latches_until_reset() {
        let mut d = LandDetector::new(LandParams::default());
        for k in 0..20 {
            d.update(&at(k as f64 * 0.01, 0.0, 0.0));
        }
        assert!(!d.touched_down(), "not before a third of the trigger time");
        for k in 20..40 {
            d.update(&at(k as f64 * 0.01, 0.0, 0.0));
        }
        assert!(d.touched_down());
        assert_eq!(d.update(&at(0.40, 5.0, 1.0)), LandStage::Flying);
        assert!(d.touched_down(), "a bounce keeps it");
        d.reset();
        assert!(!d.touched_down());
    }

    /// PX4's `hit_ground`: the descent asked at the land speed, the
    /// vehicle not moving down, the thrust still up (the controller winding
    /// down against the ground): ground contact without low thrust; the
    /// next stages still need the thrust low.
    #[test]
    fn a_descent_that_stops_is_ground_contact_at_any_thrust() {
        let mut d = LandDetector::new(LandParams::default());
        let i = |t: f64, vy: f64| LandInputs { descent_asked: true, ..at(t, 9.0, vy) };
        for k in 0..100 {
            assert_eq!(d.update(&i(k as f64 * 0.01, -0.7)), LandStage::Flying, "descending at the land speed");
        }
        let first = (100..200).find(|&k| d.update(&i(k as f64 * 0.01, 0.0)) == LandStage::GroundContact).unwrap();
        assert!((first as f64 * 0.01 - 1.0 - 1.0 / 3.0).abs() < 0.011, "{first}");
        assert!(d.touched_down());
        for k in 200..400 {
            assert_eq!(d.update(&i(k as f64 * 0.01, 0.0)), LandStage::GroundContact, "not maybe landed at 9 N");
        }
    }
}

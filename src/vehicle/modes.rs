//! Flight modes with PX4's custom_mode packing (`main << 16 | sub << 24`).

/// PX4 main modes.
pub const PX4_MAIN_AUTO: u32 = 4;
pub const PX4_MAIN_OFFBOARD: u32 = 6;
/// PX4 AUTO sub modes.
pub const PX4_SUB_TAKEOFF: u32 = 2;
pub const PX4_SUB_LOITER: u32 = 3;
pub const PX4_SUB_MISSION: u32 = 4;
pub const PX4_SUB_RTL: u32 = 5;
pub const PX4_SUB_LAND: u32 = 6;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// AUTO.LOITER: hold the position captured on entry.
    Hold,
    /// OFFBOARD: follow the streamed targets.
    Offboard,
    /// AUTO.TAKEOFF: climb to the takeoff altitude, then hold.
    Takeoff,
    /// AUTO.LAND: descend, then disarm on the ground.
    Land,
    /// AUTO.MISSION: fly the stored plan.
    Mission,
    /// AUTO.RTL: climb to RTL_RETURN_ALT above home, fly home, land, disarm.
    Rtl,
}

impl Mode {
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = match self {
            Mode::Hold => (PX4_MAIN_AUTO, PX4_SUB_LOITER),
            Mode::Offboard => (PX4_MAIN_OFFBOARD, 0),
            Mode::Takeoff => (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
            Mode::Land => (PX4_MAIN_AUTO, PX4_SUB_LAND),
            Mode::Mission => (PX4_MAIN_AUTO, PX4_SUB_MISSION),
            Mode::Rtl => (PX4_MAIN_AUTO, PX4_SUB_RTL),
        };
        (main << 16) | (sub << 24)
    }

    /// From DO_SET_MODE's param2 (main) and param3 (sub); None if unsupported.
    pub fn from_px4(main: u32, sub: u32) -> Option<Mode> {
        match (main, sub) {
            (PX4_MAIN_OFFBOARD, _) => Some(Mode::Offboard),
            (PX4_MAIN_AUTO, PX4_SUB_LOITER) => Some(Mode::Hold),
            (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF) => Some(Mode::Takeoff),
            (PX4_MAIN_AUTO, PX4_SUB_LAND) => Some(Mode::Land),
            (PX4_MAIN_AUTO, PX4_SUB_MISSION) => Some(Mode::Mission),
            (PX4_MAIN_AUTO, PX4_SUB_RTL) => Some(Mode::Rtl),
            _ => None,
        }
    }

    /// Every mode.
    pub const ALL: [Mode; 6] = [Mode::Hold, Mode::Offboard, Mode::Takeoff, Mode::Land, Mode::Mission, Mode::Rtl];

    pub fn from_custom_mode(c: u32) -> Option<Mode> {
        Self::from_px4((c >> 16) & 0xff, (c >> 24) & 0xff)
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Hold => "AUTO.LOITER",
            Mode::Offboard => "OFFBOARD",
            Mode::Takeoff => "AUTO.TAKEOFF",
            Mode::Land => "AUTO.LAND",
            Mode::Mission => "AUTO.MISSION",
            Mode::Rtl => "AUTO.RTL",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_packing() {
        assert_eq!(Mode::Offboard.custom_mode(), 6 << 16);
        assert_eq!(Mode::Hold.custom_mode(), (4 << 16) | (3 << 24));
        for m in [Mode::Hold, Mode::Offboard, Mode::Takeoff, Mode::Land, Mode::Mission, Mode::Rtl] {
            assert_eq!(Mode::from_custom_mode(m.custom_mode()), Some(m));
        }
        assert_eq!(Mode::from_px4(1, 0), None);
    }
}

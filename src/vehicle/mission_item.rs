//! Mission items: the stored form ([`Item`], MISSION_ITEM_INT's fields),
//! which commands and frames a plan may hold, each item's validation, and
//! the frame they are given in ([`Geo`]: home, the vertical plane through
//! it, and the planar coordinates of an item). Pure.

use crate::config::VehicleSettings;
use mavlink::dialects::common::*;

/// Items farther than this from the origin (m, local frames) are refused.
pub const LOCAL_RANGE: f64 = 5_000.0;

/// Where the plane is: home in geodetic coordinates, the heading of the
/// vertical plane, and how far off it an item may be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geo {
    /// Home latitude, longitude (deg) and altitude AMSL (m).
    pub lat: f64,
    pub lon: f64,
    pub alt: f64,
    /// Heading of the plane (deg from north): planar +x points this way.
    pub heading_deg: f64,
    /// Largest distance of an item from the plane (m).
    pub plane_tolerance: f64,
}

impl Default for Geo {
    fn default() -> Self {
        Self::of(&VehicleSettings::default())
    }
}

impl Geo {
    /// The plane the vehicle's settings describe.
    pub fn of(v: &VehicleSettings) -> Self {
        Self {
            lat: v.home_lat,
            lon: v.home_lon,
            alt: v.home_alt,
            heading_deg: v.plane_heading_deg,
            plane_tolerance: v.plane_tolerance,
        }
    }

    /// Write this geo's home into the settings (heading and tolerance stay).
    pub fn set_home_of(&self, v: &mut VehicleSettings) {
        v.home_lat = self.lat;
        v.home_lon = self.lon;
        v.home_alt = self.alt;
    }

    /// The same origin as PX4's simulator messages are read against
    /// (one flat-earth conversion for both, [`planar_sim::px4sim::Origin`]).
    pub fn origin(&self) -> planar_sim::px4sim::Origin {
        planar_sim::px4sim::Origin { lat: self.lat, lon: self.lon, alt: self.alt, heading_deg: self.heading_deg }
    }

    /// (north, east) of a lat/lon (degE7) relative to home, equirectangular
    /// (good to millimetres over the few kilometres a planar mission spans).
    pub fn north_east(&self, lat_e7: i32, lon_e7: i32) -> (f64, f64) {
        self.origin().north_east(lat_e7, lon_e7)
    }

    /// degE7 of a (north, east) offset from home (inverse of `north_east`).
    pub fn lat_lon(&self, n: f64, e: f64) -> (i32, i32) {
        self.origin().lat_lon(n, e)
    }

    /// (along the plane, off the plane) of a (north, east) offset.
    pub fn in_plane(&self, n: f64, e: f64) -> (f64, f64) {
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        (n * c + e * s, -n * s + e * c)
    }

    /// An item's planar (x, altitude) and its distance off the plane;
    /// None for items without a position.
    pub fn planar(&self, it: &Item) -> Option<(f64, f64, f64)> {
        #[allow(deprecated)]
        match it.frame {
            MavFrame::MAV_FRAME_LOCAL_NED => {
                let (x, off) = self.in_plane(it.x as f64 * 1e-4, it.y as f64 * 1e-4);
                Some((x, -(it.z as f64), off))
            }
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
                let (n, e) = self.north_east(it.x, it.y);
                let (x, off) = self.in_plane(n, e);
                Some((x, it.z as f64, off))
            }
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => {
                let (n, e) = self.north_east(it.x, it.y);
                let (x, off) = self.in_plane(n, e);
                Some((x, it.z as f64 - self.alt, off))
            }
            _ => None,
        }
    }
}

/// MISSION_ITEM_INT and MISSION_ITEM have the same fields but for x and y.
macro_rules! item_message {
    ($ty:ident, $it:expr, $target:expr, $x:expr, $y:expr) => {
        $ty {
            param1: $it.params[0],
            param2: $it.params[1],
            param3: $it.params[2],
            param4: $it.params[3],
            x: $x,
            y: $y,
            z: $it.z,
            seq: $it.seq,
            command: $it.command,
            target_system: $target.0,
            target_component: $target.1,
            frame: $it.frame,
            current: 0,
            autocontinue: $it.autocontinue,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }
    };
}

/// One stored item, in MISSION_ITEM_INT form (local x, y in m × 1e4; global
/// in degE7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    pub seq: u16,
    pub frame: MavFrame,
    pub command: MavCmd,
    pub autocontinue: u8,
    pub params: [f32; 4],
    pub x: i32,
    pub y: i32,
    pub z: f32,
}

fn is_local(f: MavFrame) -> bool {
    matches!(f, MavFrame::MAV_FRAME_LOCAL_NED)
}

#[allow(deprecated)]
fn is_global(f: MavFrame) -> bool {
    matches!(
        f,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// Commands a plan may hold.
pub fn supported(cmd: MavCmd) -> bool {
    use MavCmd::*;
    matches!(
        cmd,
        MAV_CMD_NAV_WAYPOINT
            | MAV_CMD_NAV_LOITER_TIME
            | MAV_CMD_NAV_LOITER_UNLIM
            | MAV_CMD_NAV_TAKEOFF
            | MAV_CMD_NAV_LAND
            | MAV_CMD_NAV_RETURN_TO_LAUNCH
            | MAV_CMD_DO_CHANGE_SPEED
            | MAV_CMD_DO_JUMP
            | MAV_CMD_NAV_DELAY
    )
}

impl Item {
    pub(super) fn from_int(m: &MISSION_ITEM_INT_DATA) -> Self {
        Item {
            seq: m.seq,
            frame: m.frame,
            command: m.command,
            autocontinue: m.autocontinue,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: m.x,
            y: m.y,
            z: m.z,
        }
    }

    /// A legacy float item, scaled to the INT form (None if x or y do not fit).
    pub(super) fn from_float(m: &MISSION_ITEM_DATA) -> Option<Self> {
        let k = if is_local(m.frame) { 1e4 } else { 1e7 };
        let (x, y) = (m.x as f64 * k, m.y as f64 * k);
        let fits = |v: f64| v.is_finite() && v.abs() < i32::MAX as f64;
        (fits(x) && fits(y)).then(|| Item {
            seq: m.seq,
            frame: m.frame,
            command: m.command,
            autocontinue: m.autocontinue,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: x.round() as i32,
            y: y.round() as i32,
            z: m.z,
        })
    }

    /// Validate against the plane; the error is the MISSION_ACK code that
    /// names what is wrong.
    pub fn check_in(&self, geo: &Geo) -> Result<(), MavMissionResult> {
        self.check()?;
        if self.has_position() {
            if let Some((x, _, off)) = geo.planar(self) {
                if x.abs() > LOCAL_RANGE {
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
                }
                if off.abs() > geo.plane_tolerance {
                    // off the plane (east of it for the default heading north)
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
                }
            }
        }
        Ok(())
    }

    /// Whether x, y are a position (not for DO_ commands, RTL, or takeoff/land
    /// items that leave them zero meaning "here").
    pub fn has_position(&self) -> bool {
        match self.command {
            MavCmd::MAV_CMD_NAV_WAYPOINT | MavCmd::MAV_CMD_NAV_LOITER_TIME | MavCmd::MAV_CMD_NAV_LOITER_UNLIM => true,
            MavCmd::MAV_CMD_NAV_TAKEOFF | MavCmd::MAV_CMD_NAV_LAND => self.x != 0 || self.y != 0,
            _ => false,
        }
    }

    /// Validate the item on its own; the error is the MISSION_ACK code.
    pub fn check(&self) -> Result<(), MavMissionResult> {
        use MavMissionResult::*;
        if !supported(self.command) {
            return Err(MAV_MISSION_UNSUPPORTED);
        }
        let nav = !matches!(
            self.command,
            MavCmd::MAV_CMD_DO_CHANGE_SPEED
                | MavCmd::MAV_CMD_DO_JUMP
                | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
                | MavCmd::MAV_CMD_NAV_DELAY
        );
        if nav && !(is_local(self.frame) || is_global(self.frame)) {
            return Err(MAV_MISSION_UNSUPPORTED_FRAME);
        }
        let codes = [
            MAV_MISSION_INVALID_PARAM1,
            MAV_MISSION_INVALID_PARAM2,
            MAV_MISSION_INVALID_PARAM3,
            MAV_MISSION_INVALID_PARAM4,
        ];
        for (p, code) in self.params.iter().zip(codes) {
            // NaN is allowed where the spec uses it for "unchanged"; infinities never.
            if p.is_infinite() {
                return Err(code);
            }
        }
        // z is an altitude for the items that fly somewhere; the others
        // (DO_CHANGE_SPEED, DO_JUMP, RTL) do not use it, and NaN there is
        // "unset" (MAVSDK sends it), as in PX4.
        let z_ok = if nav { self.z.is_finite() && self.z.abs() <= 100_000.0 } else { !self.z.is_infinite() };
        if !z_ok {
            return Err(MAV_MISSION_INVALID_PARAM7);
        }
        if nav && is_local(self.frame) {
            // m × 1e4: MAVProxy's 1e7 scaling of local items lands here.
            if (self.x as f64 * 1e-4).abs() > LOCAL_RANGE {
                return Err(MAV_MISSION_INVALID_PARAM5_X);
            }
            if (self.y as f64 * 1e-4).abs() > LOCAL_RANGE {
                return Err(MAV_MISSION_INVALID_PARAM6_Y);
            }
        }
        if nav && is_global(self.frame) {
            if self.x.unsigned_abs() > 900_000_000 {
                return Err(MAV_MISSION_INVALID_PARAM5_X);
            }
            if self.y.unsigned_abs() > 1_800_000_000 {
                return Err(MAV_MISSION_INVALID_PARAM6_Y);
            }
        }
        if self.command == MavCmd::MAV_CMD_DO_JUMP && !(self.params[0].is_finite() && self.params[0] >= 0.0) {
            return Err(MAV_MISSION_INVALID_PARAM1);
        }
        // NAV_DELAY: param1 the delay (s); −1 (wait for a time of day in
        // params 2–4) needs a clock the vehicle does not keep
        if self.command == MavCmd::MAV_CMD_NAV_DELAY && !(self.params[0].is_finite() && self.params[0] >= 0.0) {
            return Err(MAV_MISSION_INVALID_PARAM1);
        }
        Ok(())
    }

    pub fn as_int(&self, target: (u8, u8)) -> MISSION_ITEM_INT_DATA {
        item_message!(MISSION_ITEM_INT_DATA, self, target, self.x, self.y)
    }

    /// The legacy float form: local x, y in m, global in degrees.
    pub fn as_float(&self, target: (u8, u8)) -> MISSION_ITEM_DATA {
        let k = if is_local(self.frame) { 1e-4 } else { 1e-7 };
        item_message!(MISSION_ITEM_DATA, self, target, (self.x as f64 * k) as f32, (self.y as f64 * k) as f32)
    }
}

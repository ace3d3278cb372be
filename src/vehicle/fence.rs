//! The geofence as PX4 keeps it (mission_type FENCE): the items and their
//! validation, the regions they describe, and the safe set those leave in
//! the vehicle's plane. Pure.
//!
//! A polygon or circle cut by the plane (the vertical plane through the
//! planar origin along MIS_PLANE_HDG) is a set of x-intervals. The vehicle
//! must be inside every inclusion region (all of the line when there is
//! none) and outside every exclusion region, as PX4's geofence has it since
//! v1.15 (navigator/geofence.cpp: the intersection of the inclusions); GF_MAX_HOR_DIST
//! cuts the line around home, GF_MAX_VER_DIST and the floor give the
//! altitude band. [`Fence::safe_box`] gives the box the controller's barriers
//! keep the vehicle in: the allowed interval it is in, and the band.

use super::mission_item::{Geo, Item};
use crate::control::barrier::SafeBox;
use mavlink::dialects::common::*;
use nalgebra::Vector2;

/// Most fence items (more: MAV_MISSION_NO_SPACE), PX4's limit.
pub const MAX_FENCE_ITEMS: usize = 64;

/// A region's shape in plane coordinates (along the plane, off it), m.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Polygon(Vec<[f64; 2]>),
    Circle { centre: [f64; 2], radius: f64 },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    pub inclusion: bool,
    pub shape: Shape,
}

impl Region {
    /// The x-intervals of the plane's line (off = 0) inside the region,
    /// sorted and disjoint.
    pub fn cut(&self) -> Vec<(f64, f64)> {
        match &self.shape {
            Shape::Circle { centre, radius } => {
                let off = centre[1].abs();
                if off >= *radius {
                    return vec![];
                }
                let half = (radius * radius - off * off).sqrt();
                vec![(centre[0] - half, centre[0] + half)]
            }
            Shape::Polygon(v) => {
                // even-odd rule: the crossings of the line, paired in order
                let mut xs = Vec::new();
                for i in 0..v.len() {
                    let (a, b) = (v[i], v[(i + 1) % v.len()]);
                    if (a[1] > 0.0) != (b[1] > 0.0) {
                        xs.push(a[0] + (0.0 - a[1]) * (b[0] - a[0]) / (b[1] - a[1]));
                    }
                }
                xs.sort_by(f64::total_cmp);
                xs.chunks_exact(2).map(|p| (p[0], p[1])).filter(|(a, b)| b > a).collect()
            }
        }
    }

    pub fn kind(&self) -> &'static str {
        match (&self.shape, self.inclusion) {
            (Shape::Polygon(_), true) => "inclusion polygon",
            (Shape::Polygon(_), false) => "exclusion polygon",
            (Shape::Circle { .. }, true) => "inclusion circle",
            (Shape::Circle { .. }, false) => "exclusion circle",
        }
    }
}

/// Union of interval lists, sorted and merged.
fn union(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(v.len());
    for (a, b) in v {
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// The intersection of two sorted, disjoint interval lists.
fn intersect(a: &[(f64, f64)], b: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for &(p, q) in a {
        for &(r, s) in b {
            let (lo, hi) = (p.max(r), q.min(s));
            if hi > lo {
                out.push((lo, hi));
            }
        }
    }
    out
}

/// `keep` minus `cut` (both sorted and disjoint).
fn subtract(keep: &[(f64, f64)], cut: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for &(mut a, b) in keep {
        for &(c, d) in cut {
            if d <= a || c >= b {
                continue;
            }
            if c > a {
                out.push((a, c));
            }
            a = a.max(d);
        }
        if b > a {
            out.push((a, b));
        }
    }
    out
}

/// A validated fence: its items (as uploaded, for download), the regions,
/// the return point, and the allowed x-intervals of the plane.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fence {
    pub items: Vec<Item>,
    pub regions: Vec<Region>,
    /// NAV_FENCE_RETURN_POINT in the plane (x, altitude above the origin).
    pub return_point: Option<(f64, f64)>,
    /// Where on the plane's line the vehicle may be (sorted, disjoint); the
    /// whole line when there are no regions.
    pub allowed: Vec<(f64, f64)>,
}

fn is_fence_cmd(c: MavCmd) -> bool {
    use MavCmd::*;
    matches!(
        c,
        MAV_CMD_NAV_FENCE_RETURN_POINT
            | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            | MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    )
}

/// One fence item on its own: a fence command, a global frame, a valid
/// position, and for polygons a vertex count (param1) that is a whole
/// number ≥ 3, for circles a radius (param1) > 0.
pub fn check_item(it: &Item) -> Result<(), MavMissionResult> {
    use MavCmd::*;
    use MavMissionResult::*;
    if !is_fence_cmd(it.command) {
        return Err(MAV_MISSION_UNSUPPORTED);
    }
    #[allow(deprecated)]
    let global = matches!(
        it.frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    );
    if !global {
        return Err(MAV_MISSION_UNSUPPORTED_FRAME);
    }
    if it.x.unsigned_abs() > 900_000_000 {
        return Err(MAV_MISSION_INVALID_PARAM5_X);
    }
    if it.y.unsigned_abs() > 1_800_000_000 {
        return Err(MAV_MISSION_INVALID_PARAM6_Y);
    }
    let p1 = it.params[0];
    match it.command {
        MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
            if !(p1.is_finite() && p1 >= 3.0 && p1 <= MAX_FENCE_ITEMS as f32 && p1.fract() == 0.0) {
                return Err(MAV_MISSION_INVALID_PARAM1);
            }
        }
        MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
            if !(p1.is_finite() && p1 > 0.0 && p1 <= 100_000.0) {
                return Err(MAV_MISSION_INVALID_PARAM1);
            }
        }
        MAV_CMD_NAV_FENCE_RETURN_POINT => {
            if !it.z.is_finite() {
                return Err(MAV_MISSION_INVALID_PARAM7);
            }
        }
        _ => {}
    }
    Ok(())
}

/// A fence item (`cmd`, param1 `p1`) at (north, east) m from the planar
/// origin of `geo`, in MAV_FRAME_GLOBAL.
pub fn item_at(geo: &Geo, cmd: MavCmd, p1: f32, n: f64, e: f64) -> Item {
    let (lat, lon) = geo.lat_lon(n, e);
    Item {
        seq: 0,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        command: cmd,
        autocontinue: 1,
        params: [p1, 0.0, 0.0, 0.0],
        x: lat,
        y: lon,
        z: 0.0,
    }
}

/// A rally point (mission_type RALLY, stored and downloaded, not flown):
/// NAV_RALLY_POINT in a global frame.
pub fn check_rally_item(it: &Item) -> Result<(), MavMissionResult> {
    if it.command != MavCmd::MAV_CMD_NAV_RALLY_POINT {
        return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED);
    }
    let mut as_fence = *it;
    as_fence.command = MavCmd::MAV_CMD_NAV_FENCE_RETURN_POINT;
    check_item(&as_fence)
}

impl Fence {
    /// The fence these items make, or the first refused item and why: each
    /// item as [`check_item`], and a polygon's vertices consecutive, as many
    /// as each of them says (INVALID_PARAM1 otherwise).
    pub fn from_items(items: &[Item], geo: &Geo) -> Result<Fence, (usize, MavMissionResult)> {
        use MavCmd::*;
        if items.len() > MAX_FENCE_ITEMS {
            return Err((MAX_FENCE_ITEMS, MavMissionResult::MAV_MISSION_NO_SPACE));
        }
        for (i, it) in items.iter().enumerate() {
            check_item(it).map_err(|e| (i, e))?;
        }
        let plane = |it: &Item| {
            let (n, e) = geo.north_east(it.x, it.y);
            let (x, off) = geo.in_plane(n, e);
            [x, off]
        };
        let mut regions = Vec::new();
        let mut return_point = None;
        let mut i = 0;
        while i < items.len() {
            let it = &items[i];
            match it.command {
                MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                    let n = it.params[0] as usize;
                    let mut v = Vec::with_capacity(n);
                    for k in 0..n {
                        match items.get(i + k) {
                            Some(w) if w.command == it.command && w.params[0] == it.params[0] => v.push(plane(w)),
                            _ => {
                                return Err((
                                    (i + k).min(items.len() - 1),
                                    MavMissionResult::MAV_MISSION_INVALID_PARAM1,
                                ))
                            }
                        }
                    }
                    regions.push(Region {
                        inclusion: it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                        shape: Shape::Polygon(v),
                    });
                    i += n;
                }
                MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                    regions.push(Region {
                        inclusion: it.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                        shape: Shape::Circle { centre: plane(it), radius: it.params[0] as f64 },
                    });
                    i += 1;
                }
                _ => {
                    let alt = match geo.planar(it) {
                        Some((_, alt, _)) => alt,
                        None => it.z as f64,
                    };
                    return_point = Some((plane(it)[0], alt));
                    i += 1;
                }
            }
        }
        let allowed = allowed(&regions);
        Ok(Fence { items: items.to_vec(), regions, return_point, allowed })
    }

    pub fn is_empty(&self) -> bool {
        self.regions.is_empty()
    }

    /// The allowed interval containing `x`, or the nearest one when `x` is
    /// in none (`None`: no interval at all, nowhere to be).
    pub fn interval_at(&self, x: f64) -> Option<(f64, f64)> {
        self.allowed.iter().copied().min_by(|a, b| gap(*a, x).total_cmp(&gap(*b, x)))
    }
}

/// Distance from `x` to the interval (0 inside).
fn gap((a, b): (f64, f64), x: f64) -> f64 {
    (a - x).max(x - b).max(0.0)
}

fn allowed(regions: &[Region]) -> Vec<(f64, f64)> {
    let mut keep = vec![(f64::NEG_INFINITY, f64::INFINITY)];
    for r in regions.iter().filter(|r| r.inclusion) {
        keep = intersect(&keep, &union(r.cut()));
    }
    let exc: Vec<_> = regions.iter().filter(|r| !r.inclusion).flat_map(|r| r.cut()).collect();
    subtract(&keep, &union(exc))
}

/// The parts of the safe set that are parameters, around home (planar).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub home: Vector2<f64>,
    /// GF_MAX_HOR_DIST (m; 0: none).
    pub max_hor: f64,
    /// GF_MAX_VER_DIST (m above home; 0: none).
    pub max_ver: f64,
    /// The floor above home (m), when it is held now.
    pub floor: Option<f64>,
}

/// Which limit a point is past, as FENCE_STATUS names it.
pub fn breach_type(b: &SafeBox, p: Vector2<f64>) -> FenceBreach {
    if p.y < b.y.0 {
        FenceBreach::FENCE_BREACH_MINALT
    } else if p.y > b.y.1 {
        FenceBreach::FENCE_BREACH_MAXALT
    } else if p.x < b.x.0 || p.x > b.x.1 {
        FenceBreach::FENCE_BREACH_BOUNDARY
    } else {
        FenceBreach::FENCE_BREACH_NONE
    }
}

impl Limits {
    /// Nothing to enforce (no fence regions either: no barrier at all).
    pub fn none(&self) -> bool {
        self.max_hor <= 0.0 && self.max_ver <= 0.0 && self.floor.is_none()
    }
}

/// The box the barriers keep the vehicle at `x` in: the allowed interval it
/// is in (or the nearest), cut by GF_MAX_HOR_DIST around home; the altitude
/// band from the floor and GF_MAX_VER_DIST. `None` when nothing limits it.
/// An allowed set with no interval at all gives a box of zero width at home.
pub fn safe_box(fence: Option<&Fence>, x: f64, lim: &Limits) -> Option<SafeBox> {
    let fence = fence.filter(|f| !f.is_empty());
    if fence.is_none() && lim.none() {
        return None;
    }
    let mut b = SafeBox::default();
    if let Some(f) = fence {
        b.x = f.interval_at(x).unwrap_or((lim.home.x, lim.home.x));
    }
    if lim.max_hor > 0.0 {
        b.x = (b.x.0.max(lim.home.x - lim.max_hor), b.x.1.min(lim.home.x + lim.max_hor));
        if b.x.0 > b.x.1 {
            b.x = (lim.home.x, lim.home.x);
        }
    }
    if let Some(floor) = lim.floor {
        b.y.0 = lim.home.y + floor;
    }
    if lim.max_ver > 0.0 {
        b.y.1 = lim.home.y + lim.max_ver;
    }
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geo() -> Geo {
        Geo { lat: 47.0, lon: 8.0, alt: 500.0, heading_deg: 0.0, plane_tolerance: 1.0 }
    }

    fn at(geo: &Geo, cmd: MavCmd, p1: f32, n: f64, e: f64) -> Item {
        item_at(geo, cmd, p1, n, e)
    }

    fn square(geo: &Geo, cmd: MavCmd, (n0, n1): (f64, f64), (e0, e1): (f64, f64)) -> Vec<Item> {
        [(n0, e0), (n1, e0), (n1, e1), (n0, e1)].iter().map(|&(n, e)| at(geo, cmd, 4.0, n, e)).collect()
    }

    #[test]
    fn a_square_cut_by_the_plane_is_its_north_extent() {
        let g = geo();
        let f = Fence::from_items(
            &square(&g, MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (-20.0, 30.0), (-5.0, 5.0)),
            &g,
        )
        .unwrap();
        assert_eq!(f.allowed.len(), 1);
        let (a, b) = f.allowed[0];
        assert!((a + 20.0).abs() < 0.01 && (b - 30.0).abs() < 0.01, "{a} {b}");
    }

    #[test]
    fn circles_and_exclusions_combine_as_px4_has_it() {
        use MavCmd::*;
        let g = geo();
        // inclusion circle r=50 at the origin, exclusion circle r=5 at 20 m north, 3 m east
        let items = [
            at(&g, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 50.0, 0.0, 0.0),
            at(&g, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0, 20.0, 3.0),
        ];
        let f = Fence::from_items(&items, &g).unwrap();
        assert_eq!(f.allowed.len(), 2, "{:?}", f.allowed);
        let (a, b) = (f.allowed[0], f.allowed[1]);
        assert!((a.0 + 50.0).abs() < 0.01 && (a.1 - 16.0).abs() < 0.01, "{a:?}");
        assert!((b.0 - 24.0).abs() < 0.01 && (b.1 - 50.0).abs() < 0.01, "{b:?}");
        // a vehicle at 30 m is in the second interval; at 18 m (inside the exclusion) the nearest is the first
        assert_eq!(f.interval_at(30.0), Some(b));
        assert_eq!(f.interval_at(17.0), Some(a));
        // an exclusion off the plane (10 m east, r 5) changes nothing
        let off = [at(&g, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0, 0.0, 10.0)];
        assert_eq!(Fence::from_items(&off, &g).unwrap().allowed, vec![(f64::NEG_INFINITY, f64::INFINITY)]);
        // two inclusions: inside both (PX4 since v1.15); apart, nowhere
        let two = [
            at(&g, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 10.0, 0.0, 0.0),
            at(&g, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 10.0, 15.0, 0.0),
        ];
        let both = Fence::from_items(&two, &g).unwrap().allowed;
        assert_eq!(both.len(), 1);
        assert!((both[0].0 - 5.0).abs() < 0.01 && (both[0].1 - 10.0).abs() < 0.01, "{both:?}");
        let apart = [
            at(&g, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 10.0, 0.0, 0.0),
            at(&g, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 10.0, 100.0, 0.0),
        ];
        assert!(Fence::from_items(&apart, &g).unwrap().allowed.is_empty());
    }

    #[test]
    fn a_concave_polygon_gives_two_intervals() {
        let g = geo();
        // a U open to the east: the line x-axis (east = 0) crosses both arms
        let pts = [
            (0.0, -10.0),
            (30.0, -10.0),
            (30.0, 10.0),
            (20.0, 10.0),
            (20.0, -5.0),
            (10.0, -5.0),
            (10.0, 10.0),
            (0.0, 10.0),
        ];
        let items: Vec<Item> =
            pts.iter().map(|&(n, e)| at(&g, MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 8.0, n, e)).collect();
        let f = Fence::from_items(&items, &g).unwrap();
        assert_eq!(f.allowed.len(), 2, "{:?}", f.allowed);
        assert!((f.allowed[0].1 - 10.0).abs() < 0.01 && (f.allowed[1].0 - 20.0).abs() < 0.01);
    }

    #[test]
    fn px4s_refusals() {
        use MavCmd::*;
        use MavMissionResult::*;
        let g = geo();
        let sq = square(&g, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (-20.0, 30.0), (-5.0, 5.0));
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 2.0, 0.0, -4.0, 3.5] {
            let mut items = sq.clone();
            items[0].params[0] = bad;
            assert_eq!(Fence::from_items(&items, &g).unwrap_err(), (0, MAV_MISSION_INVALID_PARAM1), "count {bad}");
        }
        // counts that differ within the polygon
        let mut items = sq.clone();
        items[2].params[0] = 5.0;
        assert_eq!(Fence::from_items(&items, &g).unwrap_err().1, MAV_MISSION_INVALID_PARAM1);
        // fewer vertices than the count says
        assert_eq!(Fence::from_items(&sq[..3], &g).unwrap_err().1, MAV_MISSION_INVALID_PARAM1);
        // a mission command in a fence
        let mut items = sq.clone();
        items[1].command = MAV_CMD_NAV_WAYPOINT;
        assert_eq!(Fence::from_items(&items, &g).unwrap_err(), (1, MAV_MISSION_UNSUPPORTED));
        // a local frame
        let mut items = sq.clone();
        items[3].frame = MavFrame::MAV_FRAME_LOCAL_NED;
        assert_eq!(Fence::from_items(&items, &g).unwrap_err(), (3, MAV_MISSION_UNSUPPORTED_FRAME));
        // circle radius
        for r in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let c = [at(&g, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, r, 0.0, 0.0)];
            assert_eq!(Fence::from_items(&c, &g).unwrap_err(), (0, MAV_MISSION_INVALID_PARAM1));
        }
        // latitude out of range
        let mut c = [at(&g, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 5.0, 0.0, 0.0)];
        c[0].x = 950_000_000;
        assert_eq!(Fence::from_items(&c, &g).unwrap_err(), (0, MAV_MISSION_INVALID_PARAM5_X));
    }

    #[test]
    fn the_safe_box_is_the_interval_cut_by_the_parameters() {
        let g = geo();
        let f = Fence::from_items(
            &square(&g, MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (-20.0, 30.0), (-5.0, 5.0)),
            &g,
        )
        .unwrap();
        let lim = Limits { home: Vector2::new(0.0, 0.0), max_hor: 25.0, max_ver: 40.0, floor: Some(0.5) };
        let b = safe_box(Some(&f), 3.0, &lim).unwrap();
        assert!((b.x.0 + 20.0).abs() < 0.01 && b.x.1 == 25.0 && b.y == (0.5, 40.0), "{b:?}");
        let none = Limits { home: Vector2::zeros(), max_hor: 0.0, max_ver: 0.0, floor: None };
        assert_eq!(safe_box(None, 0.0, &none), None);
        assert_eq!(safe_box(Some(&Fence::default()), 0.0, &none), None);
        let b = safe_box(None, 0.0, &Limits { floor: None, ..lim }).unwrap();
        assert_eq!(b.x, (-25.0, 25.0));
        assert_eq!(b.y.0, f64::NEG_INFINITY);
        assert_eq!(breach_type(&b, Vector2::new(30.0, 5.0)), FenceBreach::FENCE_BREACH_BOUNDARY);
        assert_eq!(breach_type(&b, Vector2::new(0.0, 45.0)), FenceBreach::FENCE_BREACH_MAXALT);
    }
}

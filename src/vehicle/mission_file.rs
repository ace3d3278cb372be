//! Mission files: QGC WPL 110 (`.waypoints`) and QGroundControl `.plan`
//! (JSON). Parsing is pure; errors name the line or the item.

use super::mission::{Geo, Item};
use mavlink::dialects::common::{MavCmd, MavFrame};
use num_traits::FromPrimitive;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FileError {
    #[error("line {line}: {msg}")]
    Line { line: usize, msg: String },
    #[error("item {item}: {msg}")]
    Item { item: usize, msg: String },
    #[error("{0}")]
    Format(String),
}

/// A parsed mission file.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionFile {
    pub items: Vec<Item>,
    /// `.plan` files carry a planned home (lat, lon deg; alt m AMSL).
    pub home: Option<(f64, f64, f64)>,
    /// A `.plan`'s `geoFence` section as fence items (mission_type FENCE:
    /// polygon vertices 5001/5002 with the vertex count in param1, circles
    /// 5003/5004 with the radius, the breach return point 5000).
    pub fence: Vec<Item>,
}

fn local(frame: MavFrame) -> bool {
    frame == MavFrame::MAV_FRAME_LOCAL_NED
}

/// x, y as MISSION_ITEM_INT integers (m × 1e4 local, degE7 global).
fn scale(frame: MavFrame, x: f64, y: f64) -> Option<(i32, i32)> {
    let k = if local(frame) { 1e4 } else { 1e7 };
    let (a, b) = (x * k, y * k);
    (a.is_finite() && b.is_finite() && a.abs() < i32::MAX as f64 && b.abs() < i32::MAX as f64)
        .then(|| (a.round() as i32, b.round() as i32))
}

pub fn parse(text: &str) -> Result<MissionFile, FileError> {
    if text.trim_start().starts_with('{') {
        parse_plan(text)
    } else {
        parse_wpl(text)
    }
}

pub fn parse_wpl(text: &str) -> Result<MissionFile, FileError> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, l)) if l.trim_start().starts_with("QGC WPL 110") => {}
        _ => return Err(FileError::Line { line: 1, msg: "expected `QGC WPL 110`".into() }),
    }
    let mut items = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split('\t').map(|s| s.trim()).collect();
        if f.len() != 12 {
            return Err(FileError::Line { line: n, msg: format!("expected 12 tab-separated fields, got {}", f.len()) });
        }
        let num = |k: usize, what: &str| -> Result<f64, FileError> {
            f[k].parse::<f64>()
                .map_err(|_| FileError::Line { line: n, msg: format!("{what} `{}` is not a number", f[k]) })
        };
        let seq = num(0, "INDEX")? as u16;
        let frame = MavFrame::from_u8(num(2, "FRAME")? as u8)
            .ok_or(FileError::Line { line: n, msg: format!("unknown frame {}", f[2]) })?;
        let command = MavCmd::from_u16(num(3, "COMMAND")? as u16)
            .ok_or(FileError::Line { line: n, msg: format!("unknown command {}", f[3]) })?;
        let params = [num(4, "P1")? as f32, num(5, "P2")? as f32, num(6, "P3")? as f32, num(7, "P4")? as f32];
        let (x, y) = scale(frame, num(8, "X")?, num(9, "Y")?)
            .ok_or(FileError::Line { line: n, msg: "X/Y out of range".into() })?;
        let z = num(10, "Z")? as f32;
        let autocontinue = num(11, "AUTOCONTINUE")? as u8;
        if seq as usize != items.len() {
            return Err(FileError::Line { line: n, msg: format!("INDEX {seq}, expected {}", items.len()) });
        }
        items.push(Item { seq, frame, command, autocontinue, params, x, y, z });
    }
    Ok(MissionFile { items, home: None, fence: Vec::new() })
}

pub fn parse_plan(text: &str) -> Result<MissionFile, FileError> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| FileError::Format(format!(".plan JSON: {e}")))?;
    let mission = v.get("mission").ok_or(FileError::Format(".plan: no `mission`".into()))?;
    let home = mission.get("plannedHomePosition").and_then(|h| h.as_array()).and_then(|a| {
        let f = |i: usize| a.get(i).and_then(|x| x.as_f64());
        Some((f(0)?, f(1)?, f(2).unwrap_or(0.0)))
    });
    let list =
        mission.get("items").and_then(|i| i.as_array()).ok_or(FileError::Format(".plan: no `mission.items`".into()))?;
    let mut items = Vec::new();
    // QGC names items by `doJumpId` (1 for the first item: its home is 0),
    // and a DO_JUMP's param1 in a .plan is such an id, not a sequence number.
    let mut jump_ids = Vec::new();
    for (k, it) in list.iter().enumerate() {
        let err = |msg: &str| FileError::Item { item: k, msg: msg.into() };
        jump_ids.push(it.get("doJumpId").and_then(|j| j.as_i64()).unwrap_or(k as i64 + 1));
        if it.get("type").and_then(|t| t.as_str()) != Some("SimpleItem") {
            return Err(err("only SimpleItem is supported (complex items: survey, structure scan, …)"));
        }
        let command = it
            .get("command")
            .and_then(|c| c.as_u64())
            .and_then(|c| MavCmd::from_u16(c as u16))
            .ok_or(err("unknown or missing command"))?;
        let frame = it
            .get("frame")
            .and_then(|c| c.as_u64())
            .and_then(|c| MavFrame::from_u8(c as u8))
            .ok_or(err("unknown or missing frame"))?;
        let p = it.get("params").and_then(|p| p.as_array()).ok_or(err("missing params"))?;
        let pf = |i: usize| p.get(i).and_then(|x| x.as_f64()).unwrap_or(0.0);
        let (x, y) = scale(frame, pf(4), pf(5)).ok_or(err("latitude/longitude out of range"))?;
        let autocontinue = it.get("autoContinue").and_then(|a| a.as_bool()).unwrap_or(true) as u8;
        items.push(Item {
            seq: k as u16,
            frame,
            command,
            autocontinue,
            params: [pf(0) as f32, pf(1) as f32, pf(2) as f32, pf(3) as f32],
            x,
            y,
            z: pf(6) as f32,
        });
    }
    for (k, it) in items.iter_mut().enumerate() {
        if it.command == MavCmd::MAV_CMD_DO_JUMP {
            let id = it.params[0];
            let seq = jump_ids
                .iter()
                .position(|&j| j as f32 == id)
                .ok_or_else(|| FileError::Item { item: k, msg: format!("DO_JUMP to doJumpId {id}: no item has it") })?;
            it.params[0] = seq as f32;
        }
    }
    let fence = match v.get("geoFence") {
        Some(g) => parse_geofence(g)?,
        None => Vec::new(),
    };
    Ok(MissionFile { items, home, fence })
}

/// QGroundControl's `geoFence` section: `polygons: [{polygon: [[lat, lon], …],
/// inclusion}]`, `circles: [{circle: {center: [lat, lon], radius}, inclusion}]`,
/// `breachReturn: [lat, lon, alt]` (optional).
fn parse_geofence(g: &serde_json::Value) -> Result<Vec<Item>, FileError> {
    use MavCmd::*;
    let err = |msg: String| FileError::Format(format!(".plan geoFence: {msg}"));
    let mut out = Vec::new();
    // QGC writes the breach return point's altitude relative to home
    let item = |command, p1: f64, lat: f64, lon: f64, z: f64| -> Result<Item, FileError> {
        let (x, y) =
            scale(MavFrame::MAV_FRAME_GLOBAL, lat, lon).ok_or(err("latitude/longitude out of range".into()))?;
        let frame = if command == MAV_CMD_NAV_FENCE_RETURN_POINT {
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
        } else {
            MavFrame::MAV_FRAME_GLOBAL
        };
        Ok(Item { seq: 0, frame, command, autocontinue: 1, params: [p1 as f32, 0.0, 0.0, 0.0], x, y, z: z as f32 })
    };
    let inclusion = |v: &serde_json::Value| v.get("inclusion").and_then(|b| b.as_bool()).unwrap_or(true);
    let latlon = |v: &serde_json::Value| -> Option<(f64, f64)> {
        let a = v.as_array()?;
        Some((a.first()?.as_f64()?, a.get(1)?.as_f64()?))
    };
    let empty = Vec::new();
    let polygons = g.get("polygons").and_then(|p| p.as_array()).unwrap_or(&empty);
    for (k, p) in polygons.iter().enumerate() {
        let pts = p.get("polygon").and_then(|v| v.as_array()).ok_or(err(format!("polygon {k}: no `polygon`")))?;
        let cmd = if inclusion(p) {
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        } else {
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        };
        for (i, pt) in pts.iter().enumerate() {
            let (lat, lon) = latlon(pt).ok_or(err(format!("polygon {k}, vertex {i}: not [lat, lon]")))?;
            out.push(item(cmd, pts.len() as f64, lat, lon, 0.0)?);
        }
    }
    let circles = g.get("circles").and_then(|p| p.as_array()).unwrap_or(&empty);
    for (k, c) in circles.iter().enumerate() {
        let circle = c.get("circle").ok_or(err(format!("circle {k}: no `circle`")))?;
        let (lat, lon) = circle.get("center").and_then(latlon).ok_or(err(format!("circle {k}: no `center`")))?;
        let r = circle.get("radius").and_then(|r| r.as_f64()).ok_or(err(format!("circle {k}: no `radius`")))?;
        let cmd = if inclusion(c) { MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION } else { MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION };
        out.push(item(cmd, r, lat, lon, 0.0)?);
    }
    if let Some(b) = g.get("breachReturn").and_then(|b| b.as_array()) {
        if let (Some(lat), Some(lon)) = (b.first().and_then(|v| v.as_f64()), b.get(1).and_then(|v| v.as_f64())) {
            let alt = b.get(2).and_then(|v| v.as_f64()).unwrap_or(0.0);
            out.push(item(MAV_CMD_NAV_FENCE_RETURN_POINT, 0.0, lat, lon, alt)?);
        }
    }
    for (i, it) in out.iter_mut().enumerate() {
        it.seq = i as u16;
    }
    Ok(out)
}

/// The fence of a file as a table: each region, and the allowed x-intervals
/// of the plane it leaves (`None` when the file has no fence).
pub fn fence_table(file: &MissionFile, geo: &Geo) -> Result<Option<String>, FileError> {
    if file.fence.is_empty() {
        return Ok(None);
    }
    let f = super::fence::Fence::from_items(&file.fence, geo)
        .map_err(|(i, e)| FileError::Item { item: i, msg: format!("fence item refused: {e:?}") })?;
    let mut s = format!("geofence: {} regions ({} items)\n", f.regions.len(), file.fence.len());
    for r in &f.regions {
        let cut: Vec<String> = r.cut().iter().map(|(a, b)| format!("[{a:.2}, {b:.2}]")).collect();
        let shape = match &r.shape {
            super::fence::Shape::Polygon(v) => format!("{} vertices", v.len()),
            super::fence::Shape::Circle { radius, .. } => format!("radius {radius:.1} m"),
        };
        s.push_str(&format!(
            "  {:<18} {:<14} cut by the plane: {}\n",
            r.kind(),
            shape,
            if cut.is_empty() { "-".to_string() } else { cut.join(" ") }
        ));
    }
    let allowed: Vec<String> = f
        .allowed
        .iter()
        .map(|(a, b)| {
            format!(
                "[{}, {}]",
                if a.is_finite() { format!("{a:.2}") } else { "-inf".into() },
                if b.is_finite() { format!("{b:.2}") } else { "inf".into() }
            )
        })
        .collect();
    s.push_str(&format!(
        "  allowed x along the plane (m): {}\n",
        if allowed.is_empty() { "none".into() } else { allowed.join(" ") }
    ));
    if let Some((x, alt)) = f.return_point {
        s.push_str(&format!("  breach return point: x {x:.2} m, alt {alt:.2} m\n"));
    }
    Ok(Some(s))
}

/// Check every item against the plane of `geo` (the file's planned home, if
/// any, replaces geo's home first).
pub fn check(file: &MissionFile, geo: &Geo) -> Result<Geo, FileError> {
    let mut g = *geo;
    if let Some((lat, lon, alt)) = file.home {
        g.lat = lat;
        g.lon = lon;
        g.alt = alt;
    }
    for (i, it) in file.items.iter().enumerate() {
        it.check_in(&g).map_err(|e| FileError::Item { item: i, msg: format!("refused: {e:?}") })?;
    }
    Ok(g)
}

/// A table of the items, planar coordinates included.
pub fn table(file: &MissionFile, geo: &Geo) -> String {
    let mut s = format!(
        "{:>4}  {:<28} {:<34} {:>9} {:>9} {:>8} {:>8}\n",
        "seq", "command", "frame", "x (m)", "alt (m)", "p1", "p2"
    );
    for it in &file.items {
        let (x, alt) = match geo.planar(it) {
            Some((x, a, _)) if it.has_position() => (format!("{x:.2}"), format!("{a:.2}")),
            Some((_, a, _)) => ("-".into(), format!("{a:.2}")),
            None => ("-".into(), "-".into()),
        };
        s.push_str(&format!(
            "{:>4}  {:<28} {:<34} {:>9} {:>9} {:>8} {:>8}\n",
            it.seq,
            format!("{:?}", it.command).trim_start_matches("MAV_CMD_"),
            format!("{:?}", it.frame).trim_start_matches("MAV_FRAME_"),
            x,
            alt,
            it.params[0],
            it.params[1]
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wpl_parses_and_errors_name_the_line() {
        let ok = "QGC WPL 110\n0\t1\t1\t22\t0\t0\t0\t0\t0\t0\t-5\t1\n1\t0\t1\t16\t0\t0.2\t0\t0\t10\t0\t-5\t1\n";
        let f = parse(ok).unwrap();
        assert_eq!(f.items.len(), 2);
        assert_eq!(f.items[1].x, 100_000);
        assert_eq!(f.items[1].command, MavCmd::MAV_CMD_NAV_WAYPOINT);
        let e = parse("QGC WPL 110\n0\t1\t1\t16\t0\n").unwrap_err();
        assert_eq!(e, FileError::Line { line: 2, msg: "expected 12 tab-separated fields, got 5".into() });
        assert!(matches!(parse("hello").unwrap_err(), FileError::Line { line: 1, .. }));
    }

    #[test]
    fn plan_parses_home_and_items() {
        let text = r#"{"fileType":"Plan","mission":{"plannedHomePosition":[47.0,8.0,400],"items":[
            {"type":"SimpleItem","command":22,"frame":3,"params":[0,0,0,null,47.0,8.0,5],"autoContinue":true},
            {"type":"SimpleItem","command":16,"frame":3,"params":[0,0,0,null,47.00009,8.0,5],"autoContinue":true}]}}"#;
        let f = parse(text).unwrap();
        assert_eq!(f.home, Some((47.0, 8.0, 400.0)));
        let g = check(&f, &Geo::default()).unwrap();
        let (x, alt, off) = g.planar(&f.items[1]).unwrap();
        assert!((x - 10.0).abs() < 0.05 && (alt - 5.0).abs() < 1e-6 && off.abs() < 1e-6, "{x} {alt} {off}");
        // DO_JUMP's param1 is a doJumpId (QGC renumbers them from 1 when it
        // saves), converted to the sequence number of the item that has it
        let jump = r#"{"mission":{"items":[
            {"type":"SimpleItem","command":22,"frame":3,"doJumpId":11,"params":[0,0,0,null,47.0,8.0,5]},
            {"type":"SimpleItem","command":16,"frame":3,"doJumpId":12,"params":[0,0,0,null,47.00009,8.0,5]},
            {"type":"SimpleItem","command":177,"frame":2,"doJumpId":13,"params":[12,3,0,0,0,0,0]}]}}"#;
        let f = parse(jump).unwrap();
        assert_eq!(
            (f.items[2].command, f.items[2].params[0], f.items[2].params[1]),
            (MavCmd::MAV_CMD_DO_JUMP, 1.0, 3.0)
        );
        let dangling = jump.replace("[12,3,", "[14,3,");
        assert!(matches!(parse(&dangling).unwrap_err(), FileError::Item { item: 2, .. }));
        // without doJumpIds, QGC's numbering (item k has k + 1)
        let plain =
            jump.replace(r#""doJumpId":11,"#, "").replace(r#""doJumpId":12,"#, "").replace(r#""doJumpId":13,"#, "");
        assert_eq!(parse(&plain.replace("[12,3,", "[2,3,")).unwrap().items[2].params[0], 1.0);
        let bad = r#"{"mission":{"items":[{"type":"ComplexItem"}]}}"#;
        assert!(matches!(parse(bad).unwrap_err(), FileError::Item { item: 0, .. }));
    }

    #[test]
    fn a_plans_geofence_becomes_fence_items() {
        let text = r#"{"mission":{"plannedHomePosition":[47.0,8.0,400],"items":[]},
            "geoFence":{"version":2,"breachReturn":[47.0,8.0,20],
              "polygons":[{"inclusion":true,"version":1,"polygon":[[46.9998,7.9999],[47.0003,7.9999],[47.0003,8.0001],[46.9998,8.0001]]}],
              "circles":[{"inclusion":false,"version":1,"circle":{"center":[47.0002,8.0],"radius":5}}]}}"#;
        let f = parse(text).unwrap();
        assert_eq!(f.fence.len(), 6);
        assert!(f.fence[..4]
            .iter()
            .all(|i| i.command == MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION && i.params[0] == 4.0));
        assert_eq!((f.fence[4].command, f.fence[4].params[0]), (MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0));
        assert_eq!(f.fence[5].command, MavCmd::MAV_CMD_NAV_FENCE_RETURN_POINT);
        let g = check(&f, &Geo::default()).unwrap();
        let t = fence_table(&f, &g).unwrap().unwrap();
        // the polygon spans −22.2 … 33.4 m north; the exclusion 22.2 ± 5 m
        assert!(t.contains("allowed x along the plane (m): [-22.24, 17.24] [27.24, 33.36]"), "{t}");
        let bad = text.replace("[47.0003,8.0001]", "[47.0003]");
        assert!(matches!(parse(&bad).unwrap_err(), FileError::Format(_)));
    }
}

//! The crate's layers run one way (docs/ARCHITECTURE.md):
//! model (planar-sim) → config → reference → control → vehicle / analysis /
//! gcs → ulog / flights → ulog_writer → daemon → demo → main; and the pure core
//! (config, reference, control, vehicle, analysis, ulog, flights) has no sockets,
//! no runtime and no clock.
//! Read from the sources, so an import that breaks either fails here.

mod common;

use std::path::Path;

/// Each top-level module of `src/` and its layer; a module may use only
/// modules of a lower layer (and itself).
const LAYERS: &[(&str, u32)] = &[
    ("config", 0),
    ("reference", 1),
    ("control", 2),
    ("vehicle", 3),
    ("analysis", 3),
    ("gcs", 3),
    ("ulog", 4),
    ("flights", 4),
    ("ulog_writer", 5),
    ("daemon", 6),
    ("demo", 7),
];

const PURE: &[&str] = &["config", "reference", "control", "vehicle", "analysis", "ulog", "flights"];

/// What runs between a plant state and its setpoint.
const CONTROL_PATH: &[&str] = &["reference", "control", "vehicle"];

/// The code of a file without comments and without its unit tests.
fn code(text: &str, path: &Path) -> String {
    let is_test_file = path.file_name().is_some_and(|n| n.to_string_lossy().ends_with("tests.rs"));
    if is_test_file {
        return String::new();
    }
    let body = text.split("#[cfg(test)]").next().unwrap_or("");
    body.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

fn layer(module: &str) -> Option<u32> {
    LAYERS.iter().find(|(m, _)| *m == module).map(|(_, l)| *l)
}

#[test]
fn layers_run_one_way_and_the_core_is_pure() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let files = common::rust_files(&src);
    let mut problems = Vec::new();
    let mut edges = 0;
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let module = rel.iter().next().unwrap().to_string_lossy().trim_end_matches(".rs").to_string();
        let Some(own) = layer(&module) else { continue }; // lib.rs, main.rs
        let text = code(&std::fs::read_to_string(f).unwrap(), f);
        for (i, _) in text.match_indices("crate::") {
            let used: String = text[i + 7..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
            let Some(l) = layer(&used) else { continue };
            edges += 1;
            if used != module && l >= own {
                problems.push(format!("{}: uses crate::{used} (layer {l} ≥ its own {own})", rel.display()));
            }
        }
        if PURE.contains(&module.as_str()) {
            for io in ["tokio", "std::net", "UdpSocket", "Instant::now", "SystemTime", "std::thread"] {
                if text.contains(io) {
                    problems.push(format!("{}: pure module uses {io}", rel.display()));
                }
            }
        }
        // The control path never touches the file system: the parameter
        // file is written by the daemon's saver task, off the control loop
        // (issue 11: it used to be written, with fsync, inside it).
        if CONTROL_PATH.contains(&module.as_str()) {
            for fs in ["std::fs", "File::", "OpenOptions", "sync_all", "sync_data"] {
                if text.contains(fs) {
                    problems.push(format!("{}: the control path uses {fs}", rel.display()));
                }
            }
        }
    }
    assert!(edges > 20, "the scan found only {edges} crate:: uses: is it reading the sources?");
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

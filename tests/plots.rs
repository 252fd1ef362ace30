//! `--plot DIR`: every figure is written as PNG and SVG, is not blank, and draws what the run
//! measured.

use std::path::{Path, PathBuf};
use std::process::Command;

use formation::plots::FIGURES;

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("plots")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

mod common;
use common::formation_ok as formation;

/// The share of pixels that are not white, and how many distinct colours the PNG has.
fn ink(path: &Path) -> (f64, usize, image::RgbImage) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let inked = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    let colors: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    (
        inked as f64 / (img.width() * img.height()) as f64,
        colors.len(),
        img,
    )
}

/// Every figure in `dir`, as PNG (decoded, inked) and SVG (with drawn lines and `title`).
fn assert_every_figure_drawn(dir: &Path, title: &str) {
    for stem in FIGURES {
        let png = dir.join(format!("{stem}.png"));
        let (share, colors, img) = ink(&png);
        assert!(img.width() == 1200 && img.height() >= 600, "{stem}");
        // Axes, text and data: a blank or axes-only figure has far less ink and few colours.
        assert!(share > 0.02, "{stem}.png: {:.3} of it inked", share);
        assert!(colors > 20, "{stem}.png: {colors} colours");
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).expect("svg written");
        assert!(svg.starts_with("<svg"), "{stem}.svg");
        assert!(svg.contains(title), "{stem}.svg lacks its title");
        let lines = svg.matches("<polyline").count() + svg.matches("<path").count();
        assert!(lines > 3, "{stem}.svg: {lines} lines");
    }
}

#[test]
fn an_in_process_run_draws_every_figure_with_its_data() {
    let dir = scratch("inprocess");
    let out = formation(&[
        "run",
        "obstacles",
        "--inprocess",
        "--duration",
        "40",
        "--plot",
        dir.to_str().unwrap(),
    ]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("figures: 12 files"), "{said}");
    assert_every_figure_drawn(&dir, "obstacles (in process)");
    // The data are drawn, each series in its colour (the axes, grid and text are grey and black,
    // so a figure whose data went missing has none of these pixels): the tracks and altitudes
    // of the leader (blue) and wingmen (orange, green); the wingmen's formation errors; the
    // separation (blue) and clearance (green) lines; the MPC cycles (blue points); the
    // histogram bars (80 % of the colour over white).
    const BLUE: [u8; 3] = [31, 119, 180];
    const ORANGE: [u8; 3] = [255, 127, 14];
    const GREEN: [u8; 3] = [44, 160, 44];
    let over_white = |c: [u8; 3]| c.map(|v| (0.8 * f64::from(v) + 0.2 * 255.0).round() as u8);
    for (stem, colours) in [
        ("map", vec![BLUE, ORANGE, GREEN]),
        ("altitude", vec![BLUE, ORANGE, GREEN]),
        ("formation_error", vec![ORANGE, GREEN]),
        ("separation", vec![BLUE, GREEN]),
        ("mpc_solve_time", vec![BLUE]),
        ("loop_times", vec![over_white(BLUE), over_white(ORANGE)]),
    ] {
        let (_, _, img) = ink(&dir.join(format!("{stem}.png")));
        for rgb in colours {
            // Within 2 of the colour in each channel (the bars' blend may round either way).
            let n = img
                .pixels()
                .filter(|p| p.0.iter().zip(rgb).all(|(a, b)| a.abs_diff(b) <= 2))
                .count();
            assert!(n > 200, "{stem}: {n} pixels of {rgb:?}");
        }
    }
    // 40 s at 10 Hz: 400 MPC cycles; at 200 Hz, three aircraft: 24000 aircraft periods.
    let svg = std::fs::read_to_string(dir.join("mpc_solve_time.svg")).unwrap();
    assert!(svg.contains("400 cycles"), "mpc_solve_time.svg");
    let svg = std::fs::read_to_string(dir.join("loop_times.svg")).unwrap();
    assert!(svg.contains("24000 cycles"), "loop_times.svg");
    assert!(svg.contains("MPC cycle: 400 cycles"), "loop_times.svg");
    // The obstacles' clearance is drawn, not the no-obstacle note.
    let svg = std::fs::read_to_string(dir.join("separation.svg")).unwrap();
    assert!(svg.contains("smallest clearance"));
}

#[test]
fn a_stack_run_draws_each_process_kinds_execution_times() {
    let dir = scratch("stack");
    let report = dir.with_extension("json");
    formation(&[
        "run",
        "triangle",
        "--clock",
        "lockstep",
        "--duration",
        "10",
        "--plot",
        dir.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_every_figure_drawn(&dir, "triangle (process stack, clock lockstep)");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let cycles = |kind: &str| -> u64 {
        r["loops"][kind]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l["cycles"].as_u64().unwrap())
            .sum()
    };
    // Each panel counts the cycles the processes reported.
    let svg = std::fs::read_to_string(dir.join("loop_times.svg")).unwrap();
    for (panel, kind) in [
        ("sim_proc", "sim"),
        ("autopilot_proc x3", "autopilot"),
        ("mpc_proc", "mpc"),
    ] {
        let caption = format!("{panel}: {} cycles", cycles(kind));
        assert!(svg.contains(&caption), "loop_times.svg lacks '{caption}'");
    }
    // No obstacles in the triangle: the clearance panel says so.
    let svg = std::fs::read_to_string(dir.join("separation.svg")).unwrap();
    assert!(svg.contains("no obstacles in this scenario"));
}

#[test]
fn a_plot_directory_that_cannot_be_made_exits_2_before_flying() {
    let file = scratch("not-a-dir");
    std::fs::create_dir_all(file.parent().unwrap()).unwrap();
    std::fs::write(&file, "a file").unwrap();
    let target = file.join("figures");
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(["run", "triangle", "--inprocess", "--plot"])
        .arg(&target)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--plot") && err.lines().count() == 1, "{err}");
    assert!(!String::from_utf8_lossy(&out.stdout).contains("Flying"));
}

#[test]
fn the_map_of_a_run_through_a_gap_enlarges_the_pass_and_no_labels_overlap() {
    // A wall of eight cylinders across the route, with a gap narrower than the formation
    // between obstacles 3 and 4 (tests/fixtures/narrow_gap.toml).
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/narrow_gap.toml"
    );
    let scenario = formation::scenario_files::load(file).unwrap();
    let recording = formation::formation_run::run(&scenario, scenario.duration_s).unwrap();
    let metrics = recording.metrics();
    assert_eq!(metrics.collisions, 0, "{metrics:?}");
    let layout = formation::plots::map_layout(&scenario, &recording, "in process").unwrap();
    // Every aircraft crossed the wall's line inside one panel: that of the gap's obstacles.
    let wall_north = scenario.obstacles[0].center_at(0.0).x;
    let series = recording.series();
    let gap = layout
        .zooms
        .iter()
        .find(|z| z.obstacles.contains(&3) && z.obstacles.contains(&4))
        .unwrap_or_else(|| panic!("no panel of the gap: {:#?}", layout.zooms));
    for i in 0..scenario.vehicles.len() {
        let k = series.north_m[i]
            .iter()
            .position(|&n| n >= wall_north)
            .unwrap_or_else(|| panic!("aircraft {i} never reached the wall"));
        let at = (series.east_m[i][k], series.north_m[i][k]);
        assert!(
            gap.contains(at),
            "aircraft {i} crossed at {at:?}, outside {gap:?}"
        );
    }
    // And the closest approach between two aircraft has its own.
    let closest = recording.encounters().closest.unwrap();
    assert!(
        layout
            .zooms
            .iter()
            .any(|z| z.pair == Some((closest.aircraft, closest.other))
                && z.contains(closest.east_north_m))
    );
    // The labels: the panels' letters, the obstacles' names, the formation's times, the
    // distances; no two share a pixel.
    assert!(layout.labels.len() >= 8, "{:#?}", layout.labels);
    for (k, a) in layout.labels.iter().enumerate() {
        for b in &layout.labels[k + 1..] {
            assert!(!a.intersects(b), "{a:?} and {b:?} overlap");
        }
    }
}

//! The crate graph is a star, not a chain, and stays one: the laws (the aircraft model, the
//! plant, the autopilot, the MPC) and the vocabulary they share link no IPC and no command-line
//! parser, and no libc directly (std and a few numeric crates use it underneath); the MPC links neither the plant nor the autopilot; the
//! autopilot links the aircraft model, not the simulator. Read from `cargo metadata` (normal
//! dependencies on this platform), so a new `use` that breaks the shape fails here.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;
use std::sync::OnceLock;

/// Every package's normal (non-dev, non-build) dependencies on this platform, by name.
struct Graph {
    deps: BTreeMap<String, BTreeSet<String>>,
}

impl Graph {
    /// The graph for this machine's platform (read once for every test of the file).
    fn get() -> &'static Graph {
        static GRAPH: OnceLock<Graph> = OnceLock::new();
        GRAPH.get_or_init(Graph::load)
    }

    fn load() -> Graph {
        let rustc = Command::new("rustc")
            .arg("-vV")
            .output()
            .expect("rustc -vV runs");
        let host = String::from_utf8_lossy(&rustc.stdout)
            .lines()
            .find_map(|l| l.strip_prefix("host: ").map(str::to_string))
            .expect("rustc -vV names the host");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let out = Command::new(cargo)
            .args(["metadata", "--format-version", "1", "--offline"])
            .args(["--filter-platform", &host])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("cargo metadata runs");
        assert!(
            out.status.success(),
            "cargo metadata failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata is JSON");
        let name_of: BTreeMap<String, String> = meta["packages"]
            .as_array()
            .expect("packages")
            .iter()
            .map(|p| {
                (
                    p["id"].as_str().unwrap().to_string(),
                    p["name"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        let mut deps = BTreeMap::new();
        for node in meta["resolve"]["nodes"].as_array().expect("resolve nodes") {
            let name = name_of[node["id"].as_str().unwrap()].clone();
            let normal: BTreeSet<String> = node["deps"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| {
                    d["dep_kinds"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .any(|k| k["kind"].is_null())
                })
                .map(|d| name_of[d["pkg"].as_str().unwrap()].clone())
                .collect();
            deps.entry(name)
                .or_insert_with(BTreeSet::new)
                .extend(normal);
        }
        Graph { deps }
    }

    fn direct(&self, package: &str) -> &BTreeSet<String> {
        self.deps
            .get(package)
            .unwrap_or_else(|| panic!("no package {package} in the workspace"))
    }

    /// Everything `package` links, itself excluded.
    fn closure(&self, package: &str) -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut todo: Vec<&str> = self.direct(package).iter().map(String::as_str).collect();
        while let Some(p) = todo.pop() {
            if seen.insert(p.to_string()) {
                todo.extend(self.direct(p).iter().map(String::as_str));
            }
        }
        seen
    }
}

fn assert_links_none(graph: &Graph, package: &str, forbidden: &[&str]) {
    let linked = graph.closure(package);
    let found: Vec<&&str> = forbidden.iter().filter(|f| linked.contains(**f)).collect();
    assert!(found.is_empty(), "{package} links {found:?}");
}

/// The pure libraries: math and data, no IO layer.
const LAWS: [&str; 8] = [
    "shared",
    "aircraft_model",
    "plant",
    "nav",
    "autopilot",
    "stage_qp",
    "mpc",
    "links",
];

#[test]
fn the_laws_link_no_ipc_no_command_line_and_no_libc_of_their_own() {
    let g = Graph::get();
    for law in LAWS {
        assert_links_none(
            g,
            law,
            &[
                "iceoryx2",
                "clap",
                "runtime",
                "core_affinity",
                "sim_proc",
                "autopilot_proc",
                "mpc_proc",
            ],
        );
        let direct = g.direct(law);
        assert!(
            !direct.contains("libc") && !direct.contains("nix"),
            "{law} depends on libc or nix directly: {direct:?}"
        );
    }
}

#[test]
fn the_mpc_links_neither_the_simulator_nor_the_autopilot() {
    let g = Graph::get();
    for mpc in ["mpc", "mpc_proc"] {
        assert_links_none(
            g,
            mpc,
            &[
                "plant",
                "nav",
                "aircraft_model",
                "autopilot",
                "sim_proc",
                "autopilot_proc",
            ],
        );
    }
}

#[test]
fn the_autopilot_links_the_aircraft_model_not_the_simulator() {
    let g = Graph::get();
    for autopilot in ["autopilot", "autopilot_proc"] {
        assert!(g.closure(autopilot).contains("aircraft_model"));
        assert_links_none(
            g,
            autopilot,
            &["plant", "nav", "sim_proc", "mpc", "mpc_proc"],
        );
    }
    assert_links_none(g, "sim_proc", &["autopilot", "mpc", "clarabel"]);
}

//! Imports flow downward only (the layer table in `src/lib.rs`). This test reads every source
//! file, collects the `crate::<module>` paths its code uses (comments and the `#[cfg(test)]`
//! part at the end of a file are skipped: tests may wire whatever they test), and fails on any
//! import that runs upward or sideways.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Each top-level module's rank: a module may use modules of a strictly lower rank only.
const RANKS: &[(&str, u32)] = &[
    ("config", 0),
    ("model", 1),
    ("params", 1),
    ("drive", 2),
    ("telemetry", 2),
    ("record", 2),
    ("behavior", 2),
    ("sim", 3),
    ("control", 3),
    ("http", 4),
    ("mavlink", 4),
    ("link_supervisor", 4),
    ("rig", 5),
    ("bench", 6),
    ("app", 6),
];

/// Files allowed to reach one specific lower-ranked module that their layer as a whole may not.
/// (The simulator's own HTTP router talks to the simulator; nothing else in the links does.)
const ONLY_HERE: &[(&str, &str)] = &[("sim", "src/http/sim.rs")];

fn rank(m: &str) -> Option<u32> {
    RANKS.iter().find(|(n, _)| *n == m).map(|(_, r)| *r)
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("read src") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level modules a file's non-test code names as `crate::<m>`.
fn uses(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let code = line.trim_start();
        if code.starts_with("#[cfg(test)]") {
            break;
        }
        if code.starts_with("//") {
            continue;
        }
        let code = code.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + "crate::".len()..];
            let m: String = rest
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || *c == '_')
                .collect();
            if !m.is_empty() {
                out.insert(m);
            }
        }
    }
    out
}

#[test]
fn imports_flow_downward_only() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    let mut violations = Vec::new();
    let mut checked = 0;
    for f in &files {
        let rel = f.strip_prefix(root).expect("under the crate");
        let rel_s = rel.to_string_lossy().replace('\\', "/");
        let top = rel
            .components()
            .nth(1)
            .map(|c| {
                c.as_os_str()
                    .to_string_lossy()
                    .trim_end_matches(".rs")
                    .to_string()
            })
            .unwrap_or_default();
        let Some(own) = rank(&top) else {
            continue; // main.rs and lib.rs sit above everything
        };
        checked += 1;
        let text = std::fs::read_to_string(f).expect("read");
        for m in uses(&text) {
            if m == top {
                continue;
            }
            let allowed_here = ONLY_HERE.iter().any(|(t, file)| *t == m && *file == rel_s);
            match rank(&m) {
                Some(r) if r < own => {
                    let restricted =
                        ONLY_HERE.iter().any(|(t, _)| *t == m) && rank(&top) == Some(4);
                    if restricted && !allowed_here {
                        violations.push(format!("{rel_s}: uses crate::{m} (only {ONLY_HERE:?})"));
                    }
                }
                _ if allowed_here => {}
                _ => violations.push(format!("{rel_s} ({top}) uses crate::{m}")),
            }
        }
    }
    assert!(checked > 50, "only {checked} files checked");
    assert!(
        violations.is_empty(),
        "upward imports:\n{}",
        violations.join("\n")
    );
}

#[test]
fn the_checker_sees_an_upward_import() {
    let text = "use crate::config::Config;\n// crate::sim in a comment\nuse crate::sim::robot;\n#[cfg(test)]\nuse crate::app;\n";
    let u = uses(text);
    assert!(u.contains("config") && u.contains("sim"));
    assert!(!u.contains("app"), "test code is skipped");
}

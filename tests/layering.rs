//! The crate's modules depend on each other in one direction only: the order documented in
//! `src/lib.rs` (the line starting `Layers, bottom to top:`). This test reads every `crate::…`
//! path in the code of `src/` (comments stripped), maps each file to its top-level module and
//! fails on any edge that points up the order or sideways within a layer, on a cycle between
//! the files of one module, and on a pure layer that names iceoryx2 or the OS-facing modules.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A source file: its path relative to `src/` (`a/b.rs`) and its text.
type Source = (String, String);

/// The layers, bottom first, parsed from the crate doc of `src/lib.rs`: a line
/// `//! Layers, bottom to top: `a` < `b`, `c` < …` (a comma joins modules of one layer).
fn layers(lib_rs: &str) -> Vec<Vec<String>> {
    let mut text = String::new();
    let mut on = false;
    for line in lib_rs.lines() {
        let Some(doc) = line.strip_prefix("//!") else {
            continue;
        };
        if let Some(rest) = doc.trim().strip_prefix("Layers, bottom to top:") {
            on = true;
            text.push_str(rest);
        } else if on {
            if doc.trim().is_empty() {
                break;
            }
            text.push(' ');
            text.push_str(doc.trim());
        }
    }
    assert!(on, "src/lib.rs has no `Layers, bottom to top:` line");
    let text = text.trim_end_matches('.');
    text.split('<')
        .map(|layer| {
            layer
                .split(',')
                .map(|m| m.trim().trim_matches('`').to_owned())
                .filter(|m| !m.is_empty())
                .collect()
        })
        .collect()
}

/// The code of a Rust file without comments (line comments, doc comments, block comments)
/// and without the contents of string literals, so a path in prose is not an edge.
fn code_only(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if b[i] == b'"' {
            // A string literal (raw strings in this crate hold no `"` of their own).
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\'' && b.get(i + 2) == Some(&b'\'') {
            // A char literal like '"'.
            out.push_str("' '");
            i += 3;
        } else {
            out.push(b[i] as char);
            i += 1;
        }
    }
    out
}

/// The top-level module of a file under `src/` (`a/b.rs` → `a`, `a.rs` → `a`).
fn top_module(rel: &str) -> String {
    let first = rel.split('/').next().unwrap_or(rel);
    first.trim_end_matches(".rs").to_owned()
}

/// The second-level module of a file (`a/b.rs` and `a/b/c.rs` → `a::b`), `None` for a
/// module's own `mod.rs` or a top-level file.
fn sub_module(rel: &str) -> Option<String> {
    let parts: Vec<&str> = rel.split('/').collect();
    if parts.len() < 2 || (parts.len() == 2 && parts[1] == "mod.rs") {
        return None;
    }
    Some(format!(
        "{}::{}",
        parts[0],
        parts[1].trim_end_matches(".rs")
    ))
}

/// Every `crate::name` that follows `crate::` in `code` (also inside `use crate::{a, b}`).
fn crate_paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        let before = rest[..i].chars().next_back();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            // `crate::{a::b, c}`: the first segment of each item.
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let segs: Vec<String> = item
                    .trim()
                    .split("::")
                    .map(|s| s.trim().to_owned())
                    .take_while(|s| !s.is_empty() && !s.starts_with('{'))
                    .collect();
                if !segs.is_empty() {
                    out.push(segs);
                }
            }
            continue;
        }
        let segs: Vec<String> = rest
            .split("::")
            .map(|s| {
                s.chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect::<String>()
            })
            .take_while(|s| !s.is_empty())
            .take(2)
            .collect();
        if !segs.is_empty() {
            out.push(segs);
        }
    }
    out
}

/// What is wrong with the dependencies of `files` against `layers` (empty when all is well).
fn check(files: &[Source], layers: &[Vec<String>]) -> Vec<String> {
    let rank: BTreeMap<&str, usize> = layers
        .iter()
        .enumerate()
        .flat_map(|(i, l)| l.iter().map(move |m| (m.as_str(), i)))
        .collect();
    let pure: BTreeSet<&str> = ["math", "model", "observer", "control", "pipeline", "wire"]
        .into_iter()
        .chain(["safety", "faults"])
        .collect();
    let subs: BTreeSet<String> = files.iter().filter_map(|(r, _)| sub_module(r)).collect();
    let mut errors = Vec::new();
    let mut sub_edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (rel, src) in files {
        if rel == "lib.rs" {
            continue;
        }
        let from = top_module(rel);
        let Some(&from_rank) = rank.get(from.as_str()) else {
            errors.push(format!(
                "src/{rel}: module `{from}` is not in the documented layers"
            ));
            continue;
        };
        let code = code_only(src);
        if pure.contains(from.as_str()) && code.contains("iceoryx2") {
            errors.push(format!("src/{rel}: the pure layer `{from}` names iceoryx2"));
        }
        for segs in crate_paths(&code) {
            let to = &segs[0];
            if *to == from {
                if let (Some(a), Some(b)) = (sub_module(rel), segs.get(1)) {
                    let target = format!("{from}::{b}");
                    if subs.contains(&target) && target != a {
                        sub_edges.entry(a).or_default().insert(target);
                    }
                }
                continue;
            }
            let Some(&to_rank) = rank.get(to.as_str()) else {
                continue; // an item of lib.rs itself, or a macro path
            };
            if to_rank >= from_rank {
                errors.push(format!(
                    "src/{rel}: `{from}` uses `crate::{to}`, which is {} it in the documented order",
                    if to_rank == from_rank {
                        "beside"
                    } else {
                        "above"
                    }
                ));
            }
        }
        // `super::x` inside a module is an edge between its files.
        if let Some(a) = sub_module(rel)
            && rel.matches('/').count() == 1
        {
            let mut rest = code.as_str();
            while let Some(i) = rest.find("super::") {
                rest = &rest[i + "super::".len()..];
                let name: String = rest
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                let target = format!("{from}::{name}");
                if subs.contains(&target) && target != a {
                    sub_edges.entry(a.clone()).or_default().insert(target);
                }
            }
        }
    }
    // Cycles between the files of one module.
    for start in sub_edges.keys() {
        let mut stack = vec![(start.clone(), vec![start.clone()])];
        let mut seen = BTreeSet::new();
        while let Some((node, path)) = stack.pop() {
            for next in sub_edges.get(&node).into_iter().flatten() {
                if next == start {
                    let cycle = path.join(" → ");
                    errors.push(format!("a cycle: {cycle} → {start}"));
                } else if seen.insert(next.clone()) {
                    let mut p = path.clone();
                    p.push(next.clone());
                    stack.push((next.clone(), p));
                }
            }
        }
    }
    errors.sort();
    errors.dedup();
    errors
}

fn read_tree(dir: &Path, root: &Path, out: &mut Vec<Source>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            read_tree(&p, root, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            let rel = p
                .strip_prefix(root)
                .unwrap()
                .to_string_lossy()
                .replace('\\', "/");
            out.push((rel, std::fs::read_to_string(&p).unwrap()));
        }
    }
}

fn crate_sources() -> Vec<Source> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    read_tree(&root, &root, &mut files);
    files
}

fn documented_layers() -> Vec<Vec<String>> {
    let lib =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    layers(&lib)
}

#[test]
fn every_module_depends_only_on_the_layers_below_it() {
    let layers = documented_layers();
    let files = crate_sources();
    let errors = check(&files, &layers);
    assert!(
        errors.is_empty(),
        "{} dependency error(s) against the order in src/lib.rs:\n{}",
        errors.len(),
        errors.join("\n")
    );
}

#[test]
fn every_top_level_module_is_in_the_documented_order_once() {
    let layers = documented_layers();
    let mut named: Vec<&String> = layers.iter().flatten().collect();
    let n = named.len();
    named.sort();
    named.dedup();
    assert_eq!(named.len(), n, "a module is named twice in the layers");
    let mods: BTreeSet<String> = crate_sources()
        .iter()
        .filter(|(r, _)| r != "lib.rs")
        .map(|(r, _)| top_module(r))
        .collect();
    let named: BTreeSet<String> = named.into_iter().cloned().collect();
    assert_eq!(mods, named, "src/ modules vs. the documented layers");
}

#[test]
fn a_back_edge_is_refused() {
    let layers = documented_layers();
    let mut files = crate_sources();
    // The maths pointing up at the wire, as `safety` once did.
    files.push((
        "model/back_edge.rs".into(),
        "use crate::ipc::services::IpcConfig;\n".into(),
    ));
    let errors = check(&files, &layers);
    assert_eq!(
        errors,
        [
            "src/model/back_edge.rs: `model` uses `crate::ipc`, which is above it in the documented order"
        ]
    );
}

#[test]
fn a_sideways_edge_a_pure_layer_naming_iceoryx2_and_a_file_cycle_are_refused() {
    let layers: Vec<Vec<String>> = [vec!["model"], vec!["rt", "ipc"], vec!["process"]]
        .iter()
        .map(|l| l.iter().map(|s| s.to_string()).collect())
        .collect();
    let files: Vec<Source> = [
        (
            "model/a.rs",
            "use iceoryx2::prelude::*; // comment: crate::process\n",
        ),
        ("rt/mod.rs", "pub fn f() { crate::ipc::g(); }\n"),
        ("ipc/mod.rs", "pub fn g() { let _ = \"crate::process\"; }\n"),
        ("process/x.rs", "use super::y::Y; pub struct X;\n"),
        ("process/y.rs", "use crate::process::x::X; pub struct Y;\n"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    let errors = check(&files, &layers);
    assert_eq!(
        errors,
        [
            "a cycle: process::x → process::y → process::x",
            "a cycle: process::y → process::x → process::y",
            "src/model/a.rs: the pure layer `model` names iceoryx2",
            "src/rt/mod.rs: `rt` uses `crate::ipc`, which is beside it in the documented order",
        ]
    );
}

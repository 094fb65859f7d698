//! The layering of `docs/architecture.md` holds in the code: no import circle between the
//! library's files, and no layer imports one above it (physics → engine → protocol, with
//! config, analysis and io beside them; the binary above all). Imports are read from the
//! source: every `crate::…` and `super::…` path outside comments and test modules, resolved
//! to the file of the longest module prefix it names.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module path (`engine::gpu::simulation`) → source text, for every library file.
fn library_files() -> BTreeMap<String, String> {
    fn walk(dir: &Path, root: &Path, out: &mut BTreeMap<String, String>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, root, out);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = path.strip_prefix(root).unwrap().with_extension("");
            let mut module = rel.to_string_lossy().replace('/', "::");
            if let Some(parent) = module.strip_suffix("::mod") {
                module = parent.to_string();
            }
            if module == "lib" || module == "main" || module == "cli" || module.starts_with("cli::")
            {
                continue;
            }
            out.insert(module, std::fs::read_to_string(&path).unwrap());
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut out = BTreeMap::new();
    walk(&root, &root, &mut out);
    out
}

/// The code of a file without its comments and its test module.
fn code(text: &str) -> String {
    let text = text.split("#[cfg(test)]").next().unwrap_or("");
    text.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Paths following `prefix` in `code` (`crate::engine::state::Walls` → `engine::state::Walls`).
fn paths_after<'a>(code: &'a str, prefix: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find(prefix) {
        let before_ok = i == 0 || !rest[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_');
        let tail = &rest[i + prefix.len()..];
        let end = tail
            .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
            .unwrap_or(tail.len());
        if before_ok {
            out.push(tail[..end].trim_end_matches(':'));
        }
        rest = &tail[end..];
    }
    out
}

/// The file-level import graph: module → the modules (files) it imports.
fn graph(files: &BTreeMap<String, String>) -> BTreeMap<String, BTreeSet<String>> {
    let resolve = |path: &str| -> Option<String> {
        let parts: Vec<&str> = path.split("::").collect();
        (1..=parts.len())
            .rev()
            .map(|k| parts[..k].join("::"))
            .find(|m| files.contains_key(m))
    };
    let mut g = BTreeMap::new();
    for (module, text) in files {
        let code = code(text);
        let parent = module.rsplit_once("::").map_or("", |(p, _)| p);
        let mut deps = BTreeSet::new();
        let targets = paths_after(&code, "crate::")
            .into_iter()
            .map(str::to_string)
            .chain(paths_after(&code, "super::").into_iter().map(|p| {
                if parent.is_empty() {
                    p.to_string()
                } else {
                    format!("{parent}::{p}")
                }
            }));
        for t in targets {
            if let Some(m) = resolve(&t) {
                // A module's own children and its parent (a `mod.rs` declaring and
                // re-exporting them) are not imports between files.
                let own = m == *module || m.starts_with(&format!("{module}::"));
                if !own && m != parent {
                    deps.insert(m);
                }
            }
        }
        g.insert(module.clone(), deps);
    }
    g
}

#[test]
fn no_file_of_the_library_imports_itself_round_a_circle() {
    let files = library_files();
    assert!(files.len() > 50, "found only {} files", files.len());
    let g = graph(&files);
    // Depth-first search for a back edge.
    fn visit(
        m: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(m.to_string(), 1);
        stack.push(m.to_string());
        for d in &g[m] {
            match state.get(d.as_str()).copied().unwrap_or(0) {
                1 => {
                    let from = stack.iter().position(|s| s == d).unwrap();
                    let mut circle = stack[from..].to_vec();
                    circle.push(d.clone());
                    return Some(circle);
                }
                0 => {
                    if let Some(c) = visit(d, g, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(m.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in g.keys() {
        if state.get(m.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(m, &g, &mut state, &mut Vec::new()) {
                panic!("import circle: {}", c.join(" → "));
            }
        }
    }
}

#[test]
fn no_layer_imports_a_layer_above_it() {
    // What each layer may not import (docs/architecture.md, "Layers").
    let forbidden: [(&str, &[&str]); 5] = [
        (
            "physics",
            &["engine", "protocol", "config", "analysis", "io"],
        ),
        ("engine", &["protocol", "analysis", "io"]),
        ("analysis", &["protocol", "io"]),
        ("io", &["protocol", "engine"]),
        ("config", &["protocol", "engine", "io"]),
    ];
    let g = graph(&library_files());
    let mut wrong = Vec::new();
    for (module, deps) in &g {
        let layer = module.split("::").next().unwrap();
        let Some((_, not)) = forbidden.iter().find(|(l, _)| *l == layer) else {
            continue;
        };
        for d in deps {
            if not.contains(&d.split("::").next().unwrap()) {
                wrong.push(format!("{module} → {d}"));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports against the layering:\n{}",
        wrong.join("\n")
    );
}

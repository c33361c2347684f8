//! The module graph of `src/`, read from the source: no module circle, and
//! every import pointing down the layers of `docs/architecture.md`.
//!
//! Every `crate::` and `super::` path in code (comments and doc comments
//! skipped, since a doc link is no dependency) is an edge from the module
//! that writes it to the module it names. A node is a module of the crate
//! root, or a module of a layer folder (`core::blocked`); child files
//! (`core/blocked/codec.rs`) belong to their parent. Unit tests count: a
//! test module that needs a higher layer is a circle too.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers, lowest first. A module may import its own layer (without
/// circles) and every layer before it.
const LAYERS: &[&str] = &[
    "support", "core", "network", "analysis", "offline", "service", "http", "cmd",
];

/// Modules of the crate root that are not layer folders, and their layer.
const LOOSE: &[(&str, &str)] = &[
    ("cpu", "support"),
    ("heap", "support"),
    ("telemetry", "support"),
    ("network", "network"),
];

/// Crates the numerical core must not use (DESIGN's pure core: no runtime,
/// no HTTP, no SQLite, no JSON values), outside its unit tests and docs.
const NOT_IN_CORE: &[&str] = &[
    "tokio::",
    "axum::",
    "rusqlite::",
    "tower::",
    "tower_http::",
    "ureq::",
    "serde_json::",
];

/// Every `.rs` file under `dir`, with its module path.
fn modules(dir: &Path, prefix: &[String], out: &mut Vec<(Vec<String>, PathBuf)>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .expect("read src")
        .map(|e| e.expect("dir entry").path())
        .collect();
    entries.sort();
    for path in entries {
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        if path.is_dir() {
            let mut p = prefix.to_vec();
            p.push(name);
            modules(&path, &p, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            let mut p = prefix.to_vec();
            if name != "mod" && !(prefix.is_empty() && (name == "lib" || name == "main")) {
                p.push(name);
            }
            out.push((p, path));
        }
    }
}

/// The source without comments (line comments, doc comments and block
/// comments), string literals kept.
fn code(source: &str) -> String {
    let mut out = String::with_capacity(source.len());
    let bytes = source.as_bytes();
    let (mut i, mut in_str) = (0, false);
    while i < bytes.len() {
        let c = bytes[i];
        if in_str {
            out.push(c as char);
            if c == b'\\' && i + 1 < bytes.len() {
                out.push(bytes[i + 1] as char);
                i += 1;
            } else if c == b'"' {
                in_str = false;
            }
            i += 1;
        } else if c == b'"' {
            in_str = true;
            out.push('"');
            i += 1;
        } else if source[i..].starts_with("//") {
            while i < bytes.len() && bytes[i] != b'\n' {
                i += 1;
            }
        } else if source[i..].starts_with("/*") {
            let end = source[i + 2..]
                .find("*/")
                .map_or(bytes.len(), |e| i + 2 + e + 2);
            i = end;
        } else {
            out.push(c as char);
            i += 1;
        }
    }
    out
}

/// The paths (as segments) a `use` tree or expression path names, starting
/// at `s` just after `crate::` or `super::`; nested groups expanded.
fn paths_at(s: &str, base: &[String], out: &mut Vec<Vec<String>>) {
    let mut segments = base.to_vec();
    let mut rest = s;
    loop {
        let ident: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if ident.is_empty() {
            if let Some(group) = rest.strip_prefix('{') {
                // Split the group at its top-level commas.
                let (mut depth, mut start) = (0usize, 0usize);
                for (k, ch) in group.char_indices() {
                    match ch {
                        '{' => depth += 1,
                        '}' if depth == 0 => {
                            paths_at(group[start..k].trim(), &segments, out);
                            return;
                        }
                        '}' => depth -= 1,
                        ',' if depth == 0 => {
                            paths_at(group[start..k].trim(), &segments, out);
                            start = k + 1;
                        }
                        _ => {}
                    }
                }
            }
            out.push(segments);
            return;
        }
        if ident == "self" {
            out.push(segments);
            return;
        }
        segments.push(ident.clone());
        rest = &rest[ident.len()..];
        match rest.strip_prefix("::") {
            Some(r) => rest = r,
            None => {
                out.push(segments);
                return;
            }
        }
    }
}

/// The node a module path belongs to.
fn node(path: &[String]) -> Option<String> {
    let first = path.first()?;
    if LAYERS.contains(&first.as_str()) && first != "network" {
        Some(path.iter().take(2).cloned().collect::<Vec<_>>().join("::"))
    } else {
        Some(first.clone())
    }
}

/// The layer of a node.
fn layer(node: &str) -> Option<usize> {
    let first = node.split("::").next()?;
    let name = LOOSE
        .iter()
        .find(|(m, _)| *m == first)
        .map_or(first, |(_, l)| *l);
    LAYERS.iter().position(|l| *l == name)
}

struct Graph {
    edges: BTreeMap<String, BTreeSet<String>>,
    /// One place each edge is written, for the failure message.
    witness: BTreeMap<(String, String), String>,
    core_uses: Vec<String>,
}

fn graph() -> Graph {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    modules(&src, &[], &mut files);
    let nodes: BTreeSet<String> = files.iter().filter_map(|(m, _)| node(m)).collect();
    let mut g = Graph {
        edges: BTreeMap::new(),
        witness: BTreeMap::new(),
        core_uses: Vec::new(),
    };
    for (module, file) in &files {
        let Some(from) = node(module) else { continue };
        let text = code(&std::fs::read_to_string(file).expect("read a source file"));
        let mut named = Vec::new();
        for (keyword, base) in [
            ("crate::", Vec::new()),
            ("super::", {
                let mut b = module.clone();
                // `super` of a `mod.rs` file is its folder's parent.
                b.pop();
                b
            }),
        ] {
            for (at, _) in text.match_indices(keyword) {
                let before = text[..at].chars().next_back();
                if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
                    continue; // `$crate::`, `foo::crate::` or `super::super::`
                }
                let mut rest = &text[at + keyword.len()..];
                let mut base = base.clone();
                while keyword == "super::" && rest.starts_with("super::") {
                    base.pop();
                    rest = &rest["super::".len()..];
                }
                paths_at(rest, &base, &mut named);
            }
        }
        for path in named {
            // The longest prefix of the path that is a node.
            let Some(to) = (1..=path.len().min(2))
                .rev()
                .map(|n| path[..n].join("::"))
                .find(|n| nodes.contains(n))
            else {
                continue;
            };
            if to != from {
                g.witness
                    .entry((from.clone(), to.clone()))
                    .or_insert_with(|| file.display().to_string());
                g.edges.entry(from.clone()).or_default().insert(to);
            }
        }
        if module.first().is_some_and(|m| m == "core") {
            let body = text.split("#[cfg(test)]").next().unwrap_or("");
            for c in NOT_IN_CORE {
                if body.contains(c) {
                    g.core_uses.push(format!("{} uses {c}", file.display()));
                }
            }
        }
    }
    g
}

/// A circle through the graph, if there is one (depth-first search).
fn circle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        v: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(v.to_string(), 1);
        stack.push(v.to_string());
        for w in edges.get(v).into_iter().flatten() {
            match state.get(w.as_str()) {
                Some(1) => {
                    let start = stack.iter().position(|s| s == w).unwrap();
                    let mut c = stack[start..].to_vec();
                    c.push(w.clone());
                    return Some(c);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = visit(w, edges, state, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        state.insert(v.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for v in edges.keys() {
        if !state.contains_key(v.as_str())
            && let Some(c) = visit(v, edges, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

#[test]
fn the_path_reader_expands_groups() {
    let mut out = Vec::new();
    paths_at("core::{model::{A, B}, solution::Solution};", &[], &mut out);
    let joined: Vec<String> = out.iter().map(|p| p.join("::")).collect();
    assert_eq!(
        joined,
        [
            "core::model::A",
            "core::model::B",
            "core::solution::Solution"
        ]
    );
    assert_eq!(
        code("a // crate::x\n/* crate::y */ b \"//\""),
        "a \n b \"//\""
    );
    let mut edges = BTreeMap::new();
    edges.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    edges.insert("b".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(circle(&edges).unwrap(), ["a", "b", "a"]);
}

#[test]
fn no_module_imports_itself_through_others() {
    let g = graph();
    if let Some(c) = circle(&g.edges) {
        let hops: Vec<String> = c
            .windows(2)
            .map(|w| {
                format!(
                    "{} -> {} ({})",
                    w[0],
                    w[1],
                    g.witness[&(w[0].clone(), w[1].clone())]
                )
            })
            .collect();
        panic!("module circle:\n  {}", hops.join("\n  "));
    }
}

#[test]
fn imports_point_down_the_layers() {
    let g = graph();
    let mut wrong = Vec::new();
    for (from, tos) in &g.edges {
        let Some(lf) = layer(from) else {
            wrong.push(format!("{from} is in no layer (docs/architecture.md)"));
            continue;
        };
        for to in tos {
            match layer(to) {
                Some(lt) if lt <= lf => {}
                _ => wrong.push(format!(
                    "{from} ({}) imports {to} ({})",
                    g.witness[&(from.clone(), to.clone())],
                    layer(to).map_or("no layer", |l| LAYERS[l])
                )),
            }
        }
    }
    assert!(g.core_uses.is_empty(), "{:#?}", g.core_uses);
    assert!(
        wrong.is_empty(),
        "imports against the layers:\n{}",
        wrong.join("\n")
    );
}

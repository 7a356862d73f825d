//! The layer order of `rust/` (see `lib.rs`): every module uses only modules of its own or a lower
//! layer, and the files of one layer form no cycle. Read from the sources, so that the structure
//! stays as documented.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Top-level modules, bottom to top (equal numbers: the same layer).
const LAYERS: &[(&str, usize)] = &[
    ("error", 0),
    ("scalar", 0),
    ("linalg", 1),
    ("simd", 2),
    ("data", 3),
    ("kernels", 4),
    ("stats", 5),
    ("ica", 6),
    ("python", 7),
];

fn layer(module: &str) -> usize {
    LAYERS
        .iter()
        .find(|(name, _)| *name == module)
        .unwrap_or_else(|| panic!("module `{module}` has no layer: add it to LAYERS and lib.rs"))
        .1
}

/// Every `.rs` file under `dir`, recursively.
fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Module path of a file relative to `rust/` (`ica/options.rs` → `ica::options`, `ica/mod.rs`
/// → `ica`).
fn module_of(relative: &Path) -> String {
    let mut parts: Vec<String> = relative
        .with_extension("")
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts.join("::")
}

/// The code of a file without comments and without its `#[cfg(test)] mod tests` block.
fn code(text: &str) -> String {
    let end = text.find("#[cfg(test)]\nmod tests").unwrap_or(text.len());
    text[..end]
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The modules a file refers to by `crate::` paths (the longest prefix that is a module file;
/// `use crate::{a, b}` groups at the crate root are not used in this crate).
fn references(code: &str, known: &BTreeSet<String>) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (at, _) in code.match_indices("crate::") {
        let rest = &code[at + "crate::".len()..];
        let path: Vec<&str> = rest
            .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
            .next()
            .unwrap_or("")
            .split("::")
            .filter(|s| !s.is_empty())
            .collect();
        // The longest prefix that is a module file.
        let mut target = None;
        for len in (1..=path.len()).rev() {
            let candidate = path[..len].join("::");
            if known.contains(&candidate) {
                target = Some(candidate);
                break;
            }
        }
        if let Some(t) = target {
            out.insert(t);
        } else if let Some(first) = path.first() {
            if *first != "{" {
                out.insert((*first).to_string());
            }
        }
    }
    out
}

#[test]
fn modules_only_use_lower_layers_and_have_no_cycle() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("rust");
    let mut paths = Vec::new();
    files(&root, &mut paths);
    let mut sources = BTreeMap::new();
    for path in &paths {
        let relative = path.strip_prefix(&root).unwrap();
        if relative.starts_with("tests") || relative == Path::new("lib.rs") {
            continue;
        }
        let text = std::fs::read_to_string(path).unwrap();
        sources.insert(module_of(relative), code(&text));
    }
    let known: BTreeSet<String> = sources.keys().cloned().collect();
    let top = |m: &str| m.split("::").next().unwrap().to_string();
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut violations = Vec::new();
    for (module, code) in &sources {
        let mut edges = references(code, &known);
        edges.remove(module);
        for target in &edges {
            assert!(
                known.contains(target) || LAYERS.iter().any(|(n, _)| n == target),
                "{module} refers to unknown module {target}"
            );
            if layer(&top(target)) > layer(&top(module)) {
                violations.push(format!(
                    "{module} (layer {}) uses {target} (layer {})",
                    layer(&top(module)),
                    layer(&top(target))
                ));
            }
        }
        // A folder's mod.rs re-exports its files: it depends on each of them.
        for child in &known {
            if child.starts_with(&format!("{module}::")) {
                edges.insert(child.clone());
            }
        }
        graph.insert(module.clone(), edges);
    }
    assert!(
        violations.is_empty(),
        "layer order broken:\n{}",
        violations.join("\n")
    );
    // No cycle among the files (depth-first search).
    fn visit(
        m: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) {
        match state.get(m) {
            Some(2) => return,
            Some(1) => panic!("import cycle: {} -> {m}", stack.join(" -> ")),
            _ => {}
        }
        state.insert(m.to_string(), 1);
        stack.push(m.to_string());
        for next in graph.get(m).into_iter().flatten() {
            visit(next, graph, state, stack);
        }
        stack.pop();
        state.insert(m.to_string(), 2);
    }
    let mut state = BTreeMap::new();
    for m in graph.keys() {
        visit(m, &graph, &mut state, &mut Vec::new());
    }
    // Every top-level module of lib.rs has a layer.
    let lib = std::fs::read_to_string(root.join("lib.rs")).unwrap();
    for line in lib.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_suffix(';') {
            if let Some(name) = rest.rsplit("mod ").next().filter(|_| rest.contains("mod ")) {
                if name != "tests" {
                    layer(name);
                }
            }
        }
    }
}

#[test]
fn the_layer_check_sees_a_violation() {
    let known: BTreeSet<String> = ["ica::options", "stats::moments", "data"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let refs = references(
        "use crate::ica::options::Options;\nlet m = crate::stats::moments::moments(&x);\nuse crate::data::{a, b};",
        &known,
    );
    assert_eq!(
        refs,
        ["data", "ica::options", "stats::moments"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    );
    assert!(layer("ica") > layer("stats") && layer("stats") > layer("kernels"));
}

#[test]
fn only_the_binding_knows_python_and_the_stream_sits_in_its_layers() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("rust");
    let mut paths = Vec::new();
    files(&root, &mut paths);
    let mut seen = BTreeMap::new();
    for path in &paths {
        let relative = path.strip_prefix(&root).unwrap();
        if relative.starts_with("tests") {
            continue;
        }
        let text = code(&std::fs::read_to_string(path).unwrap());
        let module = module_of(relative);
        if !relative.starts_with("python") && relative != Path::new("lib.rs") {
            for word in ["pyo3", "numpy::", "PyErr", "Python<"] {
                assert!(
                    !text.contains(word),
                    "{module} uses `{word}`: only the binding layer (python/) may know Python"
                );
            }
        }
        seen.insert(module, text);
    }
    // The online separator: its state in the ICA layer, its class in the binding.
    let state = seen.get("ica::stream").expect("rust/ica/stream.rs");
    let class = seen.get("python::stream").expect("rust/python/stream.rs");
    assert!(state.contains("crate::ica::robustica::separate"));
    assert!(class.contains("crate::ica::stream::"));
    assert!(
        !seen.contains_key("stream"),
        "the stream state belongs in ica/"
    );
}

//! The shape of the agents crate, read from its sources: the modules' `crate::…`
//! references form no circle, no module imports the registry (it is the top), and no
//! algorithm imports another algorithm (what they share lives in modules below them).
//! README's layout section points here.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module name → the crate modules its non-test code names (`crate::m::…`).
fn import_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut texts = BTreeMap::new();
    for entry in std::fs::read_dir(src).expect("crates/agents/src") {
        let path = entry.expect("a source file").path();
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        if path.extension().is_some_and(|e| e == "rs") && name != "lib" {
            texts.insert(
                name,
                std::fs::read_to_string(&path).expect("readable source"),
            );
        }
    }
    let modules: BTreeSet<String> = texts.keys().cloned().collect();
    texts
        .iter()
        .map(|(name, text)| {
            let code = text.split("#[cfg(test)]").next().unwrap_or("");
            let mut deps = BTreeSet::new();
            for line in code.lines().filter(|l| !l.trim_start().starts_with("//")) {
                for (i, _) in line.match_indices("crate::") {
                    let rest = &line[i + "crate::".len()..];
                    let ident: String = rest
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    if modules.contains(&ident) && ident != *name {
                        deps.insert(ident);
                    }
                }
            }
            (name.clone(), deps)
        })
        .collect()
}

/// The algorithms the registry lists (`crate::m::ENTRY…`).
fn algorithm_modules(src: &Path) -> BTreeSet<String> {
    let registry = std::fs::read_to_string(src.join("registry.rs")).expect("registry.rs");
    registry
        .lines()
        .filter_map(|l| l.trim().strip_prefix("crate::"))
        .filter_map(|l| l.split_once("::ENTRY"))
        .map(|(m, _)| m.to_string())
        .collect()
}

/// A circle of `graph`, if it has one (depth-first search).
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(node.to_string(), 1);
        path.push(node.to_string());
        for dep in &graph[node] {
            match state.get(dep.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = path.iter().position(|n| n == dep).unwrap();
                    let mut cycle = path[start..].to_vec();
                    cycle.push(dep.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(cycle) = visit(dep, graph, state, path) {
                        return Some(cycle);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in graph.keys() {
        if state.get(node.as_str()).copied().unwrap_or(0) == 0
            && let Some(cycle) = visit(node, graph, &mut state, &mut Vec::new())
        {
            return Some(cycle);
        }
    }
    None
}

fn src() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn the_agents_crate_has_no_import_circle() {
    let graph = import_graph(&src());
    assert!(graph.len() > 20, "{} modules read", graph.len());
    if let Some(cycle) = find_cycle(&graph) {
        panic!("import circle: {}", cycle.join(" → "));
    }
}

#[test]
fn only_the_registry_imports_algorithms_and_nothing_imports_the_registry() {
    let graph = import_graph(&src());
    let algorithms = algorithm_modules(&src());
    assert!(algorithms.len() >= 10, "{algorithms:?}");
    for (module, deps) in &graph {
        // The front end above the registry: a trained agent loaded by its run's name.
        assert!(
            module == "policy" || !deps.contains("registry"),
            "{module}.rs imports the registry: the types it needs are in run_types.rs"
        );
        if module == "registry" {
            continue;
        }
        if let Some(dep) = deps.intersection(&algorithms).next() {
            panic!(
                "{module}.rs imports the algorithm {dep}.rs: move what they share into a \
                 module below both"
            );
        }
    }
}

#[test]
fn the_checks_see_a_circle_and_an_upward_import() {
    // The same reading on a made-up crate, so that the checks above cannot pass by
    // reading nothing.
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
    write("lib.rs", "pub mod a; pub mod b; pub mod registry;");
    write(
        "a.rs",
        "use crate::b::Thing;\n// crate::registry in a comment\n",
    );
    write(
        "b.rs",
        "fn f() { crate::a::g() }\n#[cfg(test)]\nmod tests { use crate::registry; }",
    );
    write("registry.rs", "    crate::a::ENTRY,\n");
    let graph = import_graph(dir.path());
    assert_eq!(graph["a"], BTreeSet::from(["b".to_string()]));
    assert_eq!(graph["b"], BTreeSet::from(["a".to_string()]));
    assert!(find_cycle(&graph).is_some());
    assert_eq!(
        algorithm_modules(dir.path()),
        BTreeSet::from(["a".to_string()])
    );
}

//! The library carries only what it uses: the command line, the progress bar, the allocator and
//! the plotting belong to the application (`app/`), and nothing in the repository points to
//! files it does not ship.

/// The `[dependencies]` table of the root manifest, one name per entry.
fn library_dependencies() -> Vec<String> {
    let manifest = include_str!("../Cargo.toml");
    let mut in_dependencies = false;
    let mut names = Vec::new();
    for line in manifest.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_dependencies = line == "[dependencies]";
            continue;
        }
        if in_dependencies && !line.is_empty() && !line.starts_with('#') {
            if let Some((name, _)) = line.split_once('=') {
                names.push(name.trim().to_string());
            }
        }
    }
    names
}

#[test]
fn the_library_has_no_application_dependencies() {
    let deps = library_dependencies();
    assert!(deps.iter().any(|d| d == "nalgebra"), "parsed {deps:?}");
    for app_only in [
        "clap",
        "indicatif",
        "mimalloc",
        "resvg",
        "statrs",
        "plotters",
    ] {
        assert!(
            !deps.iter().any(|d| d == app_only),
            "{app_only} is a library dependency: {deps:?}"
        );
    }
    assert!(
        !include_str!("../Cargo.toml").contains("\n[features]"),
        "the library has no features to switch application parts on"
    );
}

/// No file of the repository refers to briefing files that are not part of it, or reads
/// outside the repository.
#[test]
fn no_file_points_outside_the_repository() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // Built by concatenation so that this file does not match itself.
    let needles = [
        ["SPEC", ".md"].concat(),
        ["FACTS", ".md"].concat(),
        ["issue", " note"].concat(),
        ["../", "shared"].concat(),
    ];
    let mut stack: Vec<std::path::PathBuf> = [
        "src", "app", "docs", "tests", "examples", "benches", "robots",
    ]
    .iter()
    .map(|d| root.join(d))
    .collect();
    let mut files = vec![
        root.join("README.md"),
        root.join("REPRODUCTION.md"),
        root.join("Cargo.toml"),
    ];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("read dir").flatten() {
            let path = entry.path();
            if path.is_dir() {
                if !path.ends_with("target") {
                    stack.push(path);
                }
            } else if matches!(
                path.extension().and_then(|e| e.to_str()),
                Some("rs" | "md" | "toml" | "urdf" | "json")
            ) {
                files.push(path);
            }
        }
    }
    assert!(files.len() > 50, "found {} files", files.len());
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        for needle in &needles {
            assert!(
                !text.contains(needle.as_str()),
                "{} mentions {needle}",
                path.display()
            );
        }
    }
}

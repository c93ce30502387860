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
    for app_only in ["clap", "indicatif", "mimalloc", "resvg", "statrs", "plotters"] {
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

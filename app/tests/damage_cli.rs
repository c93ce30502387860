//! `versatile damage` as a user drives it: damage the shipped 3-link arm, inspect the result with
//! `versatile robot`, and every refusal (IN as OUT, an existing OUT, malformed or bad values).

use std::path::Path;

mod support;
use support::versatile;

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

const ARM: &str = "robots/planar_3link.urdf";

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_damaged_arm_is_written_and_inspected() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("broken.urdf");
    let out = versatile(&[
        "damage",
        ARM,
        "-o",
        path(&out_path),
        "--weaken",
        "joint3=0.25",
        "--lock",
        "joint2=0.5",
        "--payload",
        "link3=0.2",
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    // One line per damage, in the order typed, then where it went.
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 4, "{stdout}");
    assert!(
        lines[0].starts_with("weaken joint3=0.25: effort 10000 -> 2500"),
        "{stdout}"
    );
    assert!(
        lines[1].starts_with("lock joint2=0.5: limits [-3.1, 3.1] -> [0.5, 0.5]"),
        "{stdout}"
    );
    assert!(
        lines[2].starts_with("payload link3=0.2: at the origin of joint `tip_joint`"),
        "{stdout}"
    );
    assert!(lines[3].contains("broken.urdf") && lines[3].contains("versatile robot"));
    // The result is a URDF `versatile robot` inspects like any other.
    let robot = versatile(&["robot", path(&out_path)]);
    let described = text(&robot.stdout);
    assert!(robot.status.success(), "{}", text(&robot.stderr));
    assert!(
        described.contains("limits [0.5, 0.5] rad, effort 10000 N·m"),
        "{described}"
    );
    assert!(
        described.contains("limits [-3.1, 3.1] rad, effort 2500 N·m"),
        "{described}"
    );
    assert!(
        described.contains("3: link3 (+ merged tip): mass 1.2 kg"),
        "{described}"
    );
    let urdf = std::fs::read_to_string(&out_path).unwrap();
    assert!(
        urdf.contains("weaken joint3=0.25; lock joint2=0.5; payload link3=0.2"),
        "provenance: {urdf}"
    );
}

#[test]
fn damage_refuses_to_overwrite_its_input_or_an_existing_file() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("arm.urdf");
    std::fs::copy(
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join(ARM),
        &input,
    )
    .unwrap();
    let original = std::fs::read(&input).unwrap();
    // The same file, also spelled another way.
    let other_spelling = dir.path().join(".").join("arm.urdf");
    for out_path in [&input, &other_spelling] {
        let out = versatile(&[
            "damage",
            path(&input),
            "-o",
            path(out_path),
            "--lock",
            "joint2=0.5",
        ]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains("--out") && stderr.contains("input URDF"),
            "{stderr}"
        );
        assert_eq!(std::fs::read(&input).unwrap(), original, "IN unchanged");
    }
    // An existing OUT is kept unless --force.
    let existing = dir.path().join("kept.urdf");
    std::fs::write(&existing, "precious").unwrap();
    let args = |force: bool| {
        let mut a = vec![
            "damage",
            path(&input),
            "-o",
            path(&existing),
            "--weaken",
            "joint1=0.5",
        ];
        if force {
            a.push("--force");
        }
        versatile(&a)
    };
    let out = args(false);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("--force"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "precious");
    assert!(args(true).status.success());
    assert!(std::fs::read_to_string(&existing)
        .unwrap()
        .contains("<robot"));
}

#[test]
fn bad_damage_values_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.urdf");
    let run = |flag: &str, value: &str| {
        let out = versatile(&["damage", ARM, "-o", path(&out_path), flag, value]);
        assert!(!out_path.exists(), "{flag} {value}: nothing written");
        (out.status.code(), text(&out.stderr))
    };
    // Malformed JOINT=VALUE: clap's error, naming the flag.
    for (flag, value) in [("--lock", "joint2"), ("--weaken", "joint1=strong")] {
        let (code, stderr) = run(flag, value);
        assert_eq!(code, Some(2), "{stderr}");
        assert!(stderr.contains(flag), "{stderr}");
    }
    // Well-formed but wrong: the library's typed error, naming what is wrong.
    for (flag, value, expected) in [
        ("--lock", "elbow=0.1", "joint named `elbow`"),
        (
            "--lock",
            "joint2=4",
            "joint `joint2` at 4 rad: outside its limits [-3.1, 3.1]",
        ),
        ("--scale-link", "link2=0", "scale-link"),
        ("--payload", "link3=nan", "payload"),
        ("--scale-link", "arm=2", "link named `arm`"),
    ] {
        let (code, stderr) = run(flag, value);
        assert_eq!(code, Some(1), "{stderr}");
        assert!(stderr.contains(expected), "{flag} {value}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    let out = versatile(&["damage", ARM, "-o", path(&out_path)]);
    assert_eq!(out.status.code(), Some(2), "a damage is required");
}

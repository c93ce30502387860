//! The §5 figures of a tiny grid, read back as SVG: no legend hides data, fig. 5.1's legend
//! names the colours it shows, the reaching rewards are on a symlog axis.

use std::collections::BTreeSet;
use std::path::Path;

use versatile_app::reproduce::{reproduce, GridTask, ReproduceConfig};

fn attribute(tag: &str, name: &str) -> Option<f64> {
    let start = tag.find(&format!(" {name}=\""))? + name.len() + 3;
    tag[start..start + tag[start..].find('"')?].parse().ok()
}

/// The legend's box (its white, 85 % opaque background) in each panel, if drawn.
fn legend_box(svg: &str) -> Option<(f64, f64, f64, f64)> {
    let tag = svg
        .lines()
        .find(|l| l.starts_with("<rect") && l.contains(r#"fill-opacity="0.85""#))?;
    Some((
        attribute(tag, "x")?,
        attribute(tag, "y")?,
        attribute(tag, "width")?,
        attribute(tag, "height")?,
    ))
}

/// Points 0.5 px apart along every polyline, and every circle centre.
fn plotted(svg: &str) -> Vec<(f64, f64)> {
    let mut points = Vec::new();
    for line in svg
        .lines()
        .take_while(|l| !l.contains(r#"fill-opacity="0.85""#))
    {
        if let Some(rest) = line.strip_prefix(r#"<polyline points=""#) {
            let vertices: Vec<(f64, f64)> = rest[..rest.find('"').unwrap_or(0)]
                .split(' ')
                .filter_map(|p| {
                    let (x, y) = p.split_once(',')?;
                    Some((x.parse().ok()?, y.parse().ok()?))
                })
                .collect();
            for w in vertices.windows(2) {
                let n = (2.0 * (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).ceil() as usize;
                points.extend((0..=n.max(1)).map(|i| {
                    let t = i as f64 / n.max(1) as f64;
                    (
                        w[0].0 + t * (w[1].0 - w[0].0),
                        w[0].1 + t * (w[1].1 - w[0].1),
                    )
                }));
            }
        } else if line.starts_with("<circle") {
            points.extend(attribute(line, "cx").zip(attribute(line, "cy")));
        }
    }
    points
}

#[test]
fn figures_of_a_tiny_grid_are_legible() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path();
    reproduce(&ReproduceConfig {
        tasks: vec![GridTask::Gaussian, GridTask::Reach],
        trials: 2,
        iterations: Some(3),
        samples: 50,
        out: out.to_path_buf(),
        urdf: Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("robots/planar_3link.urdf"),
        progress: false,
        command: "test".into(),
        ..ReproduceConfig::default()
    })
    .expect("tiny grid");
    let read = |name: &str| {
        std::fs::read_to_string(out.join("figures").join(format!("{name}.svg")))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let mut with_legend = 0;
    for entry in std::fs::read_dir(out.join("figures"))
        .expect("figures")
        .flatten()
    {
        let name = entry.file_name().to_string_lossy().into_owned();
        let svg = std::fs::read_to_string(entry.path()).expect("svg");
        let Some((x, y, w, h)) = legend_box(&svg) else {
            continue;
        };
        with_legend += 1;
        let hidden = plotted(&svg)
            .into_iter()
            .filter(|(px, py)| (x..=x + w).contains(px) && (y..=y + h).contains(py))
            .count();
        assert_eq!(
            hidden, 0,
            "{name}: the legend hides {hidden} plotted points"
        );
    }
    assert!(with_legend >= 12, "{with_legend} figures with a legend");

    // Fig. 5.1: the reward and the ten options, in as many colours as the legend has entries.
    let fig = read("fig-5.1");
    let colours: BTreeSet<&str> = fig
        .lines()
        .filter(|l| l.starts_with("<polyline"))
        .filter_map(|l| l.split(r#"stroke=""#).nth(1)?.split('"').next())
        .collect();
    assert_eq!(colours.len(), 2, "{colours:?}");

    // Figs. 5.13: decade ticks of a symlog axis.
    let fig = read("fig-5.13a");
    assert!(fig.contains(">-1e5<") && fig.contains(">-10000<"), "{fig}");
}

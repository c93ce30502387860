//! `REPRODUCTION.md`: every §5 claim of the thesis, our number (mean ± std over trials) and a
//! verdict, with the figures and how the results were produced. Built from the results files
//! only, so it can be regenerated at any time (`versatile reproduce report`).

use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use crate::claims::{
    final_stat, gaussian_claims, pm, reach_claims, Claim, Verdict, MIN_TRIALS_FOR_SPREAD,
};
use crate::figures::{algo_name, CellData, CAPTIONS};
use crate::grid::GridRecord;
use crate::results::unfinished;
use versatile::Result;

/// `path` relative to `base` (both absolute), with `..` where needed; `.` for `base` itself.
fn relative_to(path: &Path, base: &Path) -> PathBuf {
    let (p, b): (Vec<Component<'_>>, Vec<Component<'_>>) =
        (path.components().collect(), base.components().collect());
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out: PathBuf = std::iter::repeat_n(Component::ParentDir, b.len() - common).collect();
    out.extend(&p[common..]);
    if out.as_os_str().is_empty() {
        out.push(".");
    }
    out
}

/// The absolute spellings of `path`: as given (if absolute), made absolute, and canonical.
fn absolute_forms(path: &Path) -> Vec<String> {
    let mut forms: Vec<String> = [
        path.is_absolute().then(|| path.to_path_buf()),
        std::path::absolute(path).ok(),
        path.canonicalize().ok(),
    ]
    .into_iter()
    .flatten()
    .map(|p| p.display().to_string())
    .filter(|p| p.len() > 1)
    .collect();
    forms.sort_by_key(|f| std::cmp::Reverse(f.len()));
    forms.dedup();
    forms
}

/// Replaces `from` by `to` where it is a whole path or a path's leading directories (not inside
/// another name: `/a/b` is not replaced in `/a/bc` or `/x/a/b`).
fn replace_path(text: &str, from: &str, to: &str) -> String {
    let name_char = |c: char| c.is_alphanumeric() || "-_.~".contains(c);
    let mut out = String::with_capacity(text.len());
    let mut last = 0;
    for (i, _) in text.match_indices(from) {
        let before = text[..i].chars().last();
        let after = text[i + from.len()..].chars().next();
        let starts = before.is_none_or(|c| c != '/' && !name_char(c));
        let ends = from.ends_with('/') || after.is_none_or(|c| !name_char(c));
        if starts && ends {
            out.push_str(&text[last..i]);
            out.push_str(to);
            last = i + from.len();
        }
    }
    out.push_str(&text[last..]);
    out
}

/// Where a report is written and what it is about.
#[derive(Debug, Clone, Copy)]
pub struct ReportPaths<'a> {
    /// The results directory.
    pub out: &'a Path,
    /// The `--publish` root, if any.
    pub publish: Option<&'a Path>,
    /// The directory the report is written into (`out` or the publish root).
    pub report_dir: &'a Path,
}

impl ReportPaths<'_> {
    /// `text` (a command line, an error message) with the absolute paths of the results
    /// directory, of the publish root and of everything under them made relative to the
    /// report, so that a published report neither leaks nor depends on where it was made.
    /// Other absolute paths (inputs elsewhere on the machine) are left as they are.
    fn relative(&self, text: &str) -> String {
        let absolute = |p: &Path| p.canonicalize().or_else(|_| std::path::absolute(p));
        let Ok(report_abs) = absolute(self.report_dir) else {
            return text.to_string();
        };
        let mut anchors: Vec<(String, String)> = [Some(self.out), self.publish]
            .into_iter()
            .flatten()
            .filter_map(|dir| {
                let rel = relative_to(&absolute(dir).ok()?, &report_abs);
                Some(
                    absolute_forms(dir)
                        .into_iter()
                        .map(move |f| (f, rel.display().to_string())),
                )
            })
            .flatten()
            .collect();
        // Deeper directories first (the results inside the publish root).
        anchors.sort_by_key(|(form, _)| std::cmp::Reverse(form.len()));
        let mut text = text.to_string();
        for (form, rel) in anchors {
            let below = if rel == "." {
                String::new()
            } else {
                format!("{rel}/")
            };
            text = replace_path(&text, &format!("{form}/"), &below);
            text = replace_path(&text, &form, &rel);
        }
        text
    }
}

/// `1 trial`, `20 trials`.
fn trials(n: usize) -> String {
    format!("{n} trial{}", if n == 1 { "" } else { "s" })
}

fn record_line(g: &GridRecord, paths: &ReportPaths<'_>) -> String {
    let rss = g
        .peak_rss_kb
        .map_or("?".into(), |k| format!("{:.0} MB", k as f64 / 1024.0));
    let backend = g
        .backend
        .map_or(String::new(), |b| format!(", backend {b:?}"));
    format!(
        "- **{}**: `{}` — {} × {} iterations × {} new samples (+{} reused), seed {}{backend}, \
         versatile {}, {} threads, wall time {:.1} s{}, peak RSS at the end of the grid (VmHWM) {rss}\n",
        g.task,
        paths.relative(&g.command),
        trials(g.trials),
        g.iterations,
        g.samples,
        g.samples,
        g.seed,
        g.crate_version,
        g.threads,
        g.wall_seconds,
        if g.resumed_trials > 0 { format!(" (this invocation; {} trials resumed)", g.resumed_trials) } else { String::new() },
    )
}

fn table(out: &mut String, claims: &[Claim]) {
    out.push_str("| Fig. | Thesis | Criterion | Ours (mean ± std over trials) | Verdict |\n|---|---|---|---|---|\n");
    for c in claims {
        let ours = if c.ours.is_empty() {
            "—"
        } else {
            c.ours.trim_end_matches("; ")
        };
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} |",
            c.figure,
            c.thesis,
            c.criterion,
            ours.replace('|', "\\|"),
            c.verdict.text()
        );
    }
    out.push('\n');
}

fn embed(out: &mut String, figures: &[PathBuf], prefix: &str, task: &str) {
    for (stem, t, caption) in CAPTIONS {
        let file = format!("{stem}.svg");
        if t == task
            && figures
                .iter()
                .any(|f| f.file_name().is_some_and(|n| *n == *file))
        {
            let _ = writeln!(
                out,
                "**Fig. {}** {caption}\n\n![{stem}]({prefix}/{file})\n",
                &stem[4..]
            );
        }
    }
}

/// The markdown text of `REPRODUCTION.md`; figures are linked as `PREFIX/<file>`, and paths in
/// commands and errors are relative to `paths.report_dir`.
pub fn markdown(
    cells: &[CellData],
    grids: &[GridRecord],
    figures: &[PathBuf],
    prefix: &str,
    paths: &ReportPaths<'_>,
) -> Result<String> {
    let mut text = String::from("# Reproducing the thesis (§5)\n\n");
    text.push_str(
        "Generated by `versatile reproduce` from its results directory (`versatile reproduce report \
         --out DIR` regenerates it). Every number is the mean ± population std over trials. \
         Verdicts apply the stated criterion to our numbers; the thesis gives few numbers, so most \
         criteria turn a qualitative sentence into a check.\n\n",
    );
    let _ = writeln!(
        text,
        "A claim that one mean is above another holds only when the difference exceeds its \
         standard error √(s₁²/(n₁−1) + s₂²/(n₂−1)) (s the population std over n trials); a \
         smaller difference, a tie in particular, is “{}” and supports neither side. Criteria on \
         the spread over trials (a std) or on how often something happens across trials need at \
         least {MIN_TRIALS_FOR_SPREAD} trials, and are “{}” with fewer.\n\n## How these \
         results were made\n",
        Verdict::WithinNoise.text(),
        Verdict::TooFewTrials.text()
    );
    for g in grids {
        text.push_str(&record_line(g, paths));
    }
    for g in grids {
        for (cell, error) in &g.failed {
            let _ = writeln!(
                text,
                "\n**Failed configuration** `{cell}`: {}. It has no summary; claims that need it \
                 are marked “not run”.",
                paths.relative(error)
            );
        }
    }
    let foreign = foreign_configurations(cells, grids);
    if !foreign.is_empty() {
        let _ = writeln!(
            text,
            "\n**Configurations from another run**: {}. Their settings differ from their grid's \
             record above (left from an earlier run, or copied in); the tables and figures show \
             them as they are, so comparisons with them are between different settings.",
            foreign.join(", ")
        );
    }
    let unfinished = unfinished(paths.out);
    if !unfinished.is_empty() {
        let list: Vec<String> = unfinished
            .iter()
            .map(|(name, trials)| format!("`{name}` ({trials} trials finished)"))
            .collect();
        let _ = writeln!(
            text,
            "\n**Unfinished configurations** (no summary.json; not in the tables and figures \
             below, `--resume` finishes them): {}.",
            list.join(", ")
        );
    }
    let reduced: Vec<String> = grids
        .iter()
        .filter(|g| {
            g.trials < 20
                || g.iterations < if g.task == "gaussian" { 70 } else { 100 }
                || g.samples < 500
        })
        .map(|g| {
            format!(
                "{} ({}, {} iterations, {} samples)",
                g.task,
                trials(g.trials),
                g.iterations,
                g.samples
            )
        })
        .collect();
    if !reduced.is_empty() {
        let _ = writeln!(
            text,
            "\n**Reduced runs** (the thesis uses 20 trials, 70 / 100 iterations, 500 + 500 samples): {}. \
             Their verdicts rest on few trials and are indicative only.",
            reduced.join(", ")
        );
    }
    if grids
        .iter()
        .any(|g| g.task == "reach" && g.backend == Some(versatile::robot::Backend::Analytic))
    {
        text.push_str("\nThe reaching grid ran on the analytic simulator (same chain and control law as the Rapier reference backend, not bit-identical to it).\n");
    }
    if let Ok(notes) = std::fs::read_to_string(notes_path(cells)) {
        let _ = writeln!(text, "\n### Notes\n\n{}", notes.trim_end());
    }
    for (task, title, claims) in [
        (
            "gaussian",
            "The Gaussian Task (§5.1)",
            gaussian_claims(cells),
        ),
        ("reach", "The reaching task (§5.2)", reach_claims(cells)),
    ] {
        let _ = writeln!(text, "\n## {title}\n");
        if !cells.iter().any(|c| c.task == task) {
            text.push_str("Not run.\n");
            continue;
        }
        let tallies: Vec<String> = Verdict::ALL
            .iter()
            .map(|v| (claims.iter().filter(|c| c.verdict == *v).count(), v))
            .filter(|(n, _)| *n > 0)
            .map(|(n, v)| format!("{n} {}", v.text()))
            .collect();
        let _ = writeln!(text, "{}\n", tallies.join(", "));
        table(&mut text, &claims);
        summary_table(&mut text, cells, task);
        embed(&mut text, figures, prefix, task);
    }
    crate::report_width::section(&mut text, paths.out)?;
    crate::report_plus::section(&mut text, paths.out)?;
    Ok(text)
}

/// The configurations whose trials, iterations, samples or seed are not those of their task's
/// grid record, with what they have.
fn foreign_configurations(cells: &[CellData], grids: &[GridRecord]) -> Vec<String> {
    cells
        .iter()
        .filter_map(|c| {
            let g = grids.iter().find(|g| g.task == c.task)?;
            let x = &c.config;
            let differences: Vec<String> = [
                (x.trials != g.trials).then(|| trials(x.trials)),
                (x.iterations != g.iterations).then(|| format!("{} iterations", x.iterations)),
                (x.samples != g.samples).then(|| format!("{} samples", x.samples)),
                (x.seed != g.seed).then(|| format!("seed {}", x.seed)),
            ]
            .into_iter()
            .flatten()
            .collect();
            (!differences.is_empty()).then(|| {
                format!(
                    "`{}/{}-k{}` ({})",
                    c.task,
                    c.algo,
                    c.options,
                    differences.join(", ")
                )
            })
        })
        .collect()
}

fn summary_table(out: &mut String, cells: &[CellData], task: &str) {
    let metrics: &[&str] = if task == "gaussian" {
        &[
            "best_option_reward",
            "diversity",
            "best_option_reward_without_best_mode",
            "best_option_reward_without_two_best_modes",
            "active_options",
        ]
    } else {
        &[
            "best_option_reward",
            "leave_one_out_diversity",
            "active_options",
        ]
    };
    let _ = writeln!(
        out,
        "Final values per configuration:\n\n| learner | K | trials | {} |\n|---|---|---|{}",
        metrics.join(" | "),
        "---|".repeat(metrics.len())
    );
    for c in cells.iter().filter(|c| c.task == task) {
        let values: Vec<String> = metrics
            .iter()
            .map(|m| final_stat(c, m).map_or("—".into(), pm))
            .collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} |",
            algo_name(&c.algo),
            c.options,
            c.summary.trials,
            values.join(" | ")
        );
    }
    out.push('\n');
}

/// `DIR/NOTES.md` (hand-written remarks appended to the report), found from a cell's directory.
fn notes_path(cells: &[CellData]) -> PathBuf {
    cells
        .first()
        .and_then(|c| c.dir.parent().and_then(std::path::Path::parent))
        .map_or_else(|| PathBuf::from("NOTES.md"), |d| d.join("NOTES.md"))
}

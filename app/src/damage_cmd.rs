//! `versatile damage IN.urdf -o OUT.urdf [--lock JOINT=ANGLE]... [--offset JOINT=RAD]...
//! [--scale-link LINK=F]... [--weaken JOINT=F]... [--payload LINK=KG]...`: a damaged copy of an
//! arm, through [`versatile::robot::damage_urdf`]. The damages apply in the order typed, across
//! flags (recovered from clap's value indices).

use std::path::{Path, PathBuf};

use clap::{ArgMatches, Args, Command, FromArgMatches};
use versatile::robot::{damage_urdf, Damage, PlanarChain};
use versatile::{Error, Result};

/// The help's epilogue: what each flag means exactly.
const AFTER_HELP: &str = "\
Damages apply in the order typed, across flags; every flag may repeat. Angles are in the
joint's own (URDF) coordinate.
  --lock JOINT=ANGLE    a stuck joint: limits collapsed to lower = upper = ANGLE (a continuous
                        joint becomes revolute); the DoF stays, so trained policies still apply.
                        ANGLE must lie within the joint's original limits. Both simulators hold
                        it rigidly.
  --offset JOINT=RAD    the joint's zero slipped: its origin turned by RAD about its axis, so
                        the physical angle is q + RAD; its limits (joint coordinates) turn too.
  --scale-link LINK=F   the link F times as long: its child joint origins, centre of mass,
                        visual/collision origins and their length along the link x F, its
                        inertia x F^2, its mass unchanged.
  --weaken JOINT=F      the motor's effort limit x F (the joint must have one).
  --payload LINK=KG     a point mass at the link's end (its child joint's origin, or the far
                        end of its geometry), combined into its <inertial> (parallel axes).
The output is plain URDF for `versatile robot OUT.urdf`, `--urdf` and task files; a comment
at its top records the source and the damages. Comments, <transmission> and <gazebo>
elements of IN are not kept.

Example: versatile damage robots/planar_3link.urdf -o broken.urdf --lock joint2=0.5 \\
           --weaken joint3=0.3";

/// The flags as clap parses them (one list per flag).
#[derive(Args)]
#[command(
    after_help = AFTER_HELP,
    group(
        clap::ArgGroup::new("damages")
            .required(true)
            .multiple(true)
            .args(["lock", "offset", "scale_link", "weaken", "payload"])
    )
)]
struct DamageFlags {
    /// The URDF to damage (never changed).
    input: PathBuf,
    /// Where to write the damaged URDF (not IN; an existing file only with --force).
    #[arg(short = 'o', long = "out", value_name = "OUT.urdf")]
    out: PathBuf,
    /// Lock JOINT at ANGLE rad (within its original limits).
    #[arg(long, value_name = "JOINT=ANGLE", value_parser = name_value)]
    lock: Vec<(String, f64)>,
    /// Shift JOINT's zero by RAD: the physical angle is q + RAD.
    #[arg(long, value_name = "JOINT=RAD", value_parser = name_value)]
    offset: Vec<(String, f64)>,
    /// Make LINK F times as long (same mass, inertia ×F²).
    #[arg(long, value_name = "LINK=F", value_parser = name_value)]
    scale_link: Vec<(String, f64)>,
    /// Multiply JOINT's effort limit by F.
    #[arg(long, value_name = "JOINT=F", value_parser = name_value)]
    weaken: Vec<(String, f64)>,
    /// Add a point mass of KG kg at LINK's end.
    #[arg(long, value_name = "LINK=KG", value_parser = name_value)]
    payload: Vec<(String, f64)>,
    /// Replace OUT if it exists.
    #[arg(long)]
    force: bool,
}

/// `versatile damage`: the flags and the damages in the order typed.
pub struct DamageArgs {
    input: PathBuf,
    out: PathBuf,
    force: bool,
    /// Every damage, in the order typed across flags.
    damages: Vec<Damage>,
}

/// `NAME=VALUE` with a finite or non-finite number (the library names a bad value).
fn name_value(text: &str) -> std::result::Result<(String, f64), String> {
    let Some((name, value)) = text.rsplit_once('=') else {
        return Err("expected NAME=VALUE, e.g. joint2=0.5".into());
    };
    if name.trim().is_empty() {
        return Err(format!("no name before `={value}`"));
    }
    let number = value
        .trim()
        .parse::<f64>()
        .map_err(|_| format!("`{value}` after `{name}=` is not a number"))?;
    Ok((name.trim().to_owned(), number))
}

/// The damages of `matches` in the order typed: each flag's values with their command-line
/// indices, merged.
fn ordered_damages(matches: &ArgMatches) -> Vec<Damage> {
    type Make = fn(String, f64) -> Damage;
    let flags: [(&str, Make); 5] = [
        ("lock", |joint, angle| Damage::Lock { joint, angle }),
        ("offset", |joint, radians| Damage::Offset { joint, radians }),
        ("scale_link", |link, factor| Damage::ScaleLink {
            link,
            factor,
        }),
        ("weaken", |joint, factor| Damage::Weaken { joint, factor }),
        ("payload", |link, mass| Damage::Payload { link, mass }),
    ];
    let mut indexed: Vec<(usize, Damage)> = Vec::new();
    for (id, make) in flags {
        let (Some(values), Some(indices)) = (
            matches.get_many::<(String, f64)>(id),
            matches.indices_of(id),
        ) else {
            continue;
        };
        for ((name, value), index) in values.zip(indices) {
            indexed.push((index, make(name.clone(), *value)));
        }
    }
    indexed.sort_by_key(|(index, _)| *index);
    indexed.into_iter().map(|(_, d)| d).collect()
}

impl FromArgMatches for DamageArgs {
    fn from_arg_matches(matches: &ArgMatches) -> std::result::Result<Self, clap::Error> {
        let flags = DamageFlags::from_arg_matches(matches)?;
        Ok(Self {
            input: flags.input,
            out: flags.out,
            force: flags.force,
            damages: ordered_damages(matches),
        })
    }

    fn update_from_arg_matches(
        &mut self,
        matches: &ArgMatches,
    ) -> std::result::Result<(), clap::Error> {
        *self = Self::from_arg_matches(matches)?;
        Ok(())
    }
}

impl Args for DamageArgs {
    fn augment_args(cmd: Command) -> Command {
        DamageFlags::augment_args(cmd)
    }

    fn augment_args_for_update(cmd: Command) -> Command {
        DamageFlags::augment_args_for_update(cmd)
    }
}

/// Whether `a` and `b` name the same existing file.
fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Runs `versatile damage`: writes OUT and prints one line per damage.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `--out` when it is IN or exists (without `--force`); the
/// loader's error for IN; the damage's error ([`versatile::robot::damage`]); [`Error::Io`] if
/// OUT cannot be written.
pub fn run(args: &DamageArgs) -> Result<()> {
    let out = &args.out;
    if same_file(&args.input, out) {
        return Err(Error::invalid(
            "--out",
            out.display(),
            "is the input URDF: refusing to overwrite it; write the damaged arm elsewhere",
        ));
    }
    if out.exists() && !args.force {
        return Err(Error::invalid(
            "--out",
            out.display(),
            "exists: pass --force to replace it, or choose another path",
        ));
    }
    // The loader reads the file first: its errors name the path, and it bounds the size.
    PlanarChain::from_urdf_file(&args.input)?;
    let text = std::fs::read_to_string(&args.input).map_err(|e| Error::io(&args.input, e))?;
    let damaged = damage_urdf(&text, &args.input.display().to_string(), &args.damages)?;
    versatile::experiment::records::write_atomic(out, damaged.urdf.as_bytes())?;
    for change in &damaged.changes {
        println!("{change}");
    }
    for dropped in &damaged.dropped {
        println!("left out: {dropped}");
    }
    println!(
        "wrote {} ({} DoF, tip frame `{}`); inspect it with `versatile robot {}`",
        out.display(),
        damaged.chain.dof(),
        damaged.chain.tip_frame().name,
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        damage: DamageArgs,
    }

    fn parse(args: &[&str]) -> std::result::Result<DamageArgs, clap::Error> {
        use clap::Parser as _;
        let mut all = vec!["damage", "in.urdf", "-o", "out.urdf"];
        all.extend(args);
        Cli::try_parse_from(all).map(|c| c.damage)
    }

    #[test]
    fn damages_keep_the_order_typed_across_flags() {
        let args = parse(&[
            "--weaken",
            "joint1=0.5",
            "--lock",
            "joint2=0.25",
            "--payload",
            "link3=2",
            "--weaken",
            "joint3=0.1",
            "--scale-link",
            "link1=1.5",
            "--offset",
            "joint1=-0.1",
        ])
        .unwrap();
        let order: Vec<String> = args.damages.iter().map(ToString::to_string).collect();
        assert_eq!(
            order,
            [
                "weaken joint1=0.5",
                "lock joint2=0.25",
                "payload link3=2",
                "weaken joint3=0.1",
                "scale-link link1=1.5",
                "offset joint1=-0.1",
            ]
        );
    }

    #[test]
    fn a_malformed_value_is_a_clap_error_naming_the_flag() {
        for (flag, bad) in [
            ("--lock", "joint2"),
            ("--offset", "=0.3"),
            ("--scale-link", "link2=long"),
            ("--weaken", "joint1="),
            ("--payload", "link3:2"),
        ] {
            let e = parse(&[flag, bad]).err().expect("rejected").to_string();
            assert!(e.contains(flag), "{flag} {bad}: {e}");
        }
        // No damage at all is refused too.
        let e = parse(&[]).err().expect("rejected").to_string();
        assert!(e.contains("--lock"), "{e}");
    }
}

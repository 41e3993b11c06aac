//! The `fxz` command-line tool. All printing happens here; the library never prints.

use clap::{Parser, Subcommand};
use fxz::analysis::{AnalyzeOptions, analyze};
use fxz::mesh::operator::{Energy, MassKind};
use std::path::PathBuf;
use std::process::ExitCode;

/// fxz: compress facial and mesh animation with the elastic surface model of Yano & Harada
/// (2009). A few control points drive the surface through bi-Laplacian basis functions; each
/// frame or morph target is stored as control-point displacements plus a quantised residual.
#[derive(Parser)]
#[command(name = "fxz", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit the paper's representation (basis + parameters, no residual) for several
    /// control-point counts and report the error of each, with stage timings.
    ///
    /// Example: fxz analyze face.glb --control-points 16,47,128,256 --json
    Analyze {
        /// Input: .glb/.gltf with morph targets, or .pc2 (rest mesh beside it or --rest).
        input: PathBuf,
        /// Comma-separated control-point counts.
        #[arg(long, value_delimiter = ',', default_value = "16,47,128,256")]
        control_points: Vec<usize>,
        /// Rest mesh (OBJ) for a PC2 cache.
        #[arg(long)]
        rest: Option<PathBuf>,
        /// Stretching weight ks.
        #[arg(long, default_value_t = 0.0)]
        ks: f64,
        /// Bending weight kb.
        #[arg(long, default_value_t = 1.0)]
        kb: f64,
        /// Mass matrix: voronoi or barycentric.
        #[arg(long, default_value = "voronoi")]
        mass: String,
        /// Area-weighted fit instead of the paper's unweighted one.
        #[arg(long)]
        area_weighted: bool,
        /// Print one JSON object per control-point count instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fxz: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn parse_mass(s: &str) -> Result<MassKind, fxz::Error> {
    match s {
        "voronoi" => Ok(MassKind::Voronoi),
        "barycentric" => Ok(MassKind::Barycentric),
        _ => Err(fxz::Error::InvalidArgument(format!("--mass must be voronoi or barycentric, not '{s}'"))),
    }
}

fn run(cli: Cli) -> Result<(), fxz::Error> {
    match cli.command {
        Command::Analyze { input, control_points, rest, ks, kb, mass, area_weighted, json } => {
            let anim = fxz::io::read(&input, rest.as_deref())?;
            let opts = AnalyzeOptions {
                counts: control_points,
                energy: Energy { ks, kb, mass: parse_mass(&mass)? },
                area_weighted,
                ..Default::default()
            };
            let a = analyze(&anim, &opts, |s| eprintln!("fxz: {s}"))?;
            for w in a.warnings.iter().take(10) {
                eprintln!("fxz: warning: {w}");
            }
            if a.warnings.len() > 10 {
                eprintln!("fxz: ... and {} more warnings", a.warnings.len() - 10);
            }
            if json {
                for r in &a.rows {
                    let o = serde_json::json!({
                        "input": input.display().to_string(),
                        "vertices": a.vertices,
                        "welded_vertices": a.welded_vertices,
                        "fixed": a.fixed,
                        "frames": a.frames,
                        "columns": a.columns,
                        "mode": format!("{:?}", a.mode).to_lowercase(),
                        "diagonal": a.diagonal,
                        "control_points": r.control_points,
                        "kg_percent": r.error.kg_percent,
                        "rms": r.error.rms,
                        "max": r.error.max,
                        "p99": r.error.p99,
                        "rms_rel": r.error.rms_rel(),
                        "max_rel": r.error.max_rel(),
                        "p99_rel": r.error.p99_rel(),
                        "greedy_rounds": r.rounds,
                        "seconds": {
                            "weld": a.weld_seconds,
                            "operator": a.operator_seconds,
                            "select": r.select_seconds,
                            "basis": r.basis_seconds,
                            "fit": r.fit_seconds,
                            "measure": r.measure_seconds,
                        }
                    });
                    println!("{o}");
                }
            } else {
                println!(
                    "{}: {} vertices ({} welded, {} fixed), {} frames, {} {} fitted, diagonal {:.4}",
                    input.display(),
                    a.vertices,
                    a.welded_vertices,
                    a.fixed,
                    a.frames,
                    a.columns,
                    if a.mode == fxz::prepare::Mode::Frames { "frames" } else { "targets" },
                    a.diagonal
                );
                println!("weld {:.3}s, operator+symbolic {:.3}s", a.weld_seconds, a.operator_seconds);
                println!(
                    "{:>6} {:>9} {:>10} {:>10} {:>10}   {:>8} {:>8} {:>8} {:>8}",
                    "m", "KG %", "rms/diag", "p99/diag", "max/diag", "select s", "basis s", "fit s", "meas s"
                );
                for r in &a.rows {
                    println!(
                        "{:>6} {:>9.4} {:>10.3e} {:>10.3e} {:>10.3e}   {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                        r.control_points,
                        r.error.kg_percent,
                        r.error.rms_rel(),
                        r.error.p99_rel(),
                        r.error.max_rel(),
                        r.select_seconds,
                        r.basis_seconds,
                        r.fit_seconds,
                        r.measure_seconds
                    );
                }
            }
            Ok(())
        }
    }
}

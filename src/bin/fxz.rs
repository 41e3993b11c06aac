//! The `fxz` command-line tool. All printing happens here; the library never prints.

use clap::{Parser, Subcommand, ValueEnum};
use fxz::analysis::{AnalyzeOptions, analyze};
use fxz::encode::{BasisKind, EncodeOptions, EncodeReport, FixedChoice, Mode, encode};
use fxz::export::{self, CacheFormat};
use fxz::fit::metrics::ErrorReport;
use fxz::landmarks::Landmarks;
use fxz::mesh::operator::{Energy, MassKind};
use fxz::muscle::MuscleFace;
use fxz::report::{
    AnalyzeJson, BatchFileJson, BatchJson, CompareJson, EncodeJson, InfoJson, VerifyJson,
};
use fxz::{Decoder, Error};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// fxz compresses facial and mesh animation with the elastic surface model of Yano & Harada
/// (2009): a few control points drive the surface through bi-Laplacian basis functions; each
/// morph target or frame is stored as control-point displacements, plus a quantised residual
/// that brings the error down to what you ask for (--max-error).
///
/// Typical use:
///   fxz encode face.glb face.fxz                       compress to a max error of 0.05 % of
///                                                      the diagonal (--max-error 0.1%, or
///                                                      none for the paper's basis alone)
///   fxz info face.fxz                                  what is inside
///   fxz decode face.fxz face_decoded.glb               play it in any glTF viewer
///   fxz verify face.fxz --against face.glb             measure the error again
///   fxz analyze face.glb --control-points 16,47,128    how good is the basis alone?
#[derive(Parser)]
#[command(
    name = "fxz",
    version,
    about,
    verbatim_doc_comment,
    after_help = "Files: `-` as an input reads stdin (a .glb/.gltf for encode and pack, a .fxz\n\
for decode, info and verify); `-` as an output writes stdout (encode: the .fxz, pack and\n\
decode: a .glb), and the human summary then goes to stderr.\n\n\
Exit codes: 0 success; 1 error (bad file, I/O); 2 usage (bad arguments or options);\n\
3 verify: the measured error exceeds --max-error; 141 stdout closed early."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// No progress and no summary (errors and warnings still go to stderr; --json output is
    /// still printed).
    #[arg(long, short, global = true)]
    quiet: bool,
    /// Also write the command's JSON report (the --json object, with "schema" and
    /// "generator") to this file (encode, pack, verify, compare, analyze, info).
    #[arg(long, global = true, value_name = "FILE")]
    report: Option<PathBuf>,
}

/// Set once from the command line: `--quiet`, `--report`, and whether stdout carries data
/// (an output of `-`), in which case summaries go to stderr.
static QUIET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
static STDOUT_IS_DATA: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
static REPORT: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();

/// A human summary line: stdout, or stderr when stdout carries data; nothing with --quiet.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::sync::atomic::Ordering;
        if !QUIET.load(Ordering::Relaxed) {
            if STDOUT_IS_DATA.load(Ordering::Relaxed) {
                eprintln!($($t)*);
            } else {
                println!($($t)*);
            }
        }
    }};
}

fn reporting() -> bool {
    REPORT.get().is_some_and(|r| r.is_some())
}

/// Emits a JSON report (`text` from [`fxz::report::to_json`]): printed with --json, written
/// to --report FILE when given.
fn emit_text(text: String, print: bool) -> Result<(), Error> {
    if print {
        if STDOUT_IS_DATA.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!("{text}");
        } else {
            println!("{text}");
        }
    }
    if let Some(Some(path)) = REPORT.get() {
        write_atomic(path, format!("{text}\n").as_bytes(), &[])?;
    }
    Ok(())
}

/// [`emit_text`] of `command`'s report, built only when it goes somewhere.
macro_rules! emit_report {
    ($command:expr, $body:expr, $print:expr) => {{
        let print = $print;
        if print || reporting() {
            emit_text(fxz::report::to_json($command, $body), print)
        } else {
            Ok(())
        }
    }};
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    /// Morph targets → expressions mode; vertex caches → frames mode.
    Auto,
    /// One parameter set per frame. Under --max-error a cache whose every frame lies on a
    /// coarse lattice of its own (converted from MD2, which stores bytes × a per-frame scale)
    /// is also written in lattice mode, which reproduces those positions exactly, and the
    /// smaller file is kept (`fxz info` shows the mode).
    Frames,
    /// One parameter set per morph target plus the weight tracks.
    Expressions,
}

#[derive(Clone, Copy, ValueEnum)]
enum BasisArg {
    /// The decoder rebuilds the basis (0 bytes; needs the decoder's solver feature).
    Implicit,
    /// The basis is quantised into the file (decoders need no sparse solver).
    Stored,
}

#[derive(clap::Args)]
struct InputArgs {
    /// Input: .glb/.gltf with morph targets (and weight animation), .pc2 or .mdd (rest mesh
    /// NAME_ref.obj / NAME_frame0.obj / NAME.obj beside it, or --rest), or a folder of
    /// same-topology .obj files.
    input: PathBuf,
    /// Rest mesh (OBJ, same vertex order) for a PC2/MDD cache or an OBJ sequence.
    #[arg(long)]
    rest: Option<PathBuf>,
    /// glTF: the mesh to read, by name or index (default: the one with the most morph data).
    #[arg(long)]
    mesh: Option<String>,
    /// glTF: the animation to read, by name or index (default: every animation that drives
    /// the mesh, back to back, each kept as a named clip).
    #[arg(long)]
    animation: Option<String>,
    /// Frame rate: times of a vertex cache's or OBJ sequence's frames (replacing the file's
    /// own), or the rate at which a glTF weight track is resampled (with its own interpolation).
    #[arg(long)]
    fps: Option<f64>,
}

impl InputArgs {
    fn read(&self) -> Result<fxz::io::Animation, Error> {
        let opts = fxz::io::gltf::Options {
            mesh: self.mesh.clone(),
            animation: self.animation.clone(),
            ..Default::default()
        };
        let mut a = if is_stdio(&self.input) {
            // No extension to go by: stdin carries a GLB or a glTF JSON (external buffers
            // are refused: there is no asset folder).
            let b = read_file(&self.input)?;
            if !(b.starts_with(b"glTF") || b.trim_ascii_start().starts_with(b"{")) {
                return Err(Error::input(
                    "<stdin>",
                    "fxz reads a .glb or .gltf from stdin (a cache needs its rest mesh beside it)",
                ));
            }
            fxz::io::gltf::parse(&b, None, "<stdin>", &opts)?
        } else {
            fxz::io::read_with(&self.input, self.rest.as_deref(), &opts)?
        };
        if let Some(fps) = self.fps {
            a.retime(fps, fxz::Limits::default().max_frames as usize)?;
        }
        Ok(a)
    }
}

#[derive(clap::Args)]
struct EnergyArgs {
    /// Stretching weight ks (membrane energy).
    #[arg(long, default_value_t = 0.0)]
    ks: f64,
    /// Bending weight kb (thin-plate energy; the paper's choice for faces).
    #[arg(long, default_value_t = 1.0)]
    kb: f64,
    /// Mass matrix of the bending term: voronoi (mixed Voronoi areas) or barycentric.
    #[arg(long, default_value = "voronoi")]
    mass: String,
}

#[derive(Subcommand)]
enum Command {
    /// Compress an animation into a .fxz file and report error and size.
    ///
    /// The error is measured on what a decoder reconstructs from the written bytes. With
    /// --max-error the residual layer guarantees that bound on every vertex of every frame;
    /// without it, fxz writes the paper's representation (basis + parameters only) and
    /// reports what that costs. The output is written atomically.
    ///
    /// Example: fxz encode face.glb face.fxz --max-error 0.1%
    Encode(EncodeArgs),
    /// Put a glb's morph targets inside it compressed (the FXZ_morph_compression extension).
    ///
    /// The animated mesh's morph-target positions are encoded (expressions mode, in the
    /// mesh's own space, each target within --max-error) into a .fxz carried in a buffer view;
    /// the targets' POSITION accessors keep their counts but no data, so a viewer without the
    /// extension shows the rest pose. Everything else is kept; bytes nothing references any
    /// more are dropped. `fxz decode OUT.glb PLAIN.glb` and the three.js plugin in web/
    /// read it back. See spec/FXZ_morph_compression.md.
    ///
    /// Example: fxz pack face.glb face_fxz.glb --max-error 0.05%
    Pack(PackArgs),
    /// Decode a .fxz file to a glb (plays in glTF viewers) or a PC2/MDD vertex cache.
    ///
    /// Expressions-mode files become the reconstructed morph targets plus the weight
    /// animation. Frames-mode files become 3·m morph targets (the basis times each axis)
    /// driven by the parameter tracks when the file has no residual and 3·m is below the
    /// frame count, else one target per frame with one-hot weights; both are exact. The glb
    /// keeps the original's vertex count and order (seam copies included).
    ///
    /// With --template ORIG.glb (expressions mode), the decoded morph targets go back into
    /// the original asset instead: its vertices, materials, textures, skin, other meshes
    /// and animations are kept.
    ///
    /// Example: fxz decode face.fxz face.glb --template original.glb
    Decode(DecodeArgs),
    /// Show what a .fxz file holds: header, sections and sizes, target names.
    Info(InfoArgs),
    /// Decode a .fxz file and measure its error against the original animation.
    Verify(VerifyArgs),
    /// Measure one animation against another whose vertices may be numbered differently
    /// (another tool's output, e.g. `gltfpack -cc`, or a decoded glb), in the same metrics
    /// as `fxz verify`.
    ///
    /// Each reference vertex is matched to the candidate vertex within --radius of its rest
    /// position whose motion is closest; the candidate is sampled at the reference's key
    /// times.
    ///
    /// Example: fxz compare facecap_plain.glb facecap_gltfpack.glb
    Compare(CompareArgs),
    /// Fit the paper's representation (basis + parameters, no residual) for several
    /// control-point counts and report the error of each, with stage timings.
    ///
    /// Example: fxz analyze face.glb --control-points 16,47,128,256 --json
    Analyze(AnalyzeArgs),
    /// Blend an expressions-mode file's targets into one face (paper eq. 7) and write it as
    /// a glb (a static mesh) or a .fxz (one target named "blend" over the same mesh and
    /// control points, so decode, render and clone work on it).
    ///
    /// Weights are given by target name (or index) and are not clamped. An importance map
    /// (JSON array, one factor per control point) attenuates control points individually.
    ///
    /// Example: fxz blend face.fxz --weights jawOpen=0.6,smile_L=1 blended.glb
    Blend(BlendArgs),
    /// Deform a face with a muscle rig (paper section 6) and write the result as a glb.
    ///
    /// The control points come from the landmarks file; contractions move them through the
    /// rig; the basis carries the motion to the whole surface. RIG is a rig file or
    /// `builtin:six`, the built-in rig placed by MPEG-4 feature-point names with the six
    /// canonical expressions (surprise, fear, disgust, anger, happiness, sadness). With
    /// `--expression all` the glb holds every expression of the rig as a morph target and
    /// an animation that shows each in turn. Files: spec/LANDMARKS.md.
    ///
    /// Example: fxz muscle builtin:six --mesh corpora/synth_face.glb --landmarks corpora/landmarks/synth_face_mpeg4.json --expression happiness smile.glb
    Muscle(MuscleArgs),
    /// Clone a face's expressions onto another face mesh (paper section 5) as a new .fxz.
    ///
    /// The source must be an expressions-mode file encoded with --landmarks SRC.json; the
    /// target landmarks list the corresponding vertices of the target mesh in the same order.
    /// Parameters are normalised by FAPU (the "es" pairs) and aligned between the two faces.
    ///
    /// Example: fxz clone ict.fxz --target other.obj --landmarks ict.json --target-landmarks other.json other.fxz
    Clone(CloneArgs),
    /// Render a frame of a .fxz file to a PNG (shaded, camera on +z looking at the face),
    /// optionally coloured by the per-vertex error against the original.
    ///
    /// Example: fxz render face.fxz --frame 120 --heatmap --against face.glb err.png
    Render(RenderArgs),
    /// Write the built-in synthetic face animation (the embedded default in corpora/).
    Synth(SynthArgs),
}

#[derive(clap::Args)]
struct EncodeArgs {
    #[command(flatten)]
    input: InputArgs,
    /// Output .fxz file (`-`: stdout). With --out-dir: another input.
    output: PathBuf,
    /// With --out-dir: more inputs (files, or folders whose .glb/.gltf/.pc2/.mdd files are
    /// all encoded).
    more: Vec<PathBuf>,
    /// Batch mode: every positional argument is an input, each written to DIR/NAME.fxz;
    /// files are encoded on all cores, one failure does not stop the others, and a
    /// summary table follows (exit 1 if any failed).
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// Print each stage of the encode with the seconds elapsed when it began (to stderr),
    /// to see where a long encode spends its time.
    #[arg(long)]
    timings: bool,
    /// Number of control points (default: with --max-error, the smallest file found by a
    /// search from 512 (fewer on small meshes) that doubles the count while the file
    /// shrinks, else halves it down to 32 — from the top when it can double only once, in
    /// expressions mode, halving from there only where the top's residual does not
    /// outweigh its parameters, and then, in expressions mode where the best count is the
    /// largest tried, could not be doubled and left a residual at least a third of its
    /// parameters, every moving vertex; on small inputs (at most 100,000 vertices ×
    /// targets or frames) the halving goes one step past the first count that does not
    /// pay, then the counts halfway between the best and its tried neighbours are tried
    /// while that gap is an eighth of it or more; without --max-error, 128).
    /// Larger counts encode more slowly.
    #[arg(long)]
    control_points: Option<usize>,
    /// Control points given as a JSON file: {"control_points": [vertex, ...]} or a bare
    /// array of file vertex indices.
    #[arg(long)]
    landmarks: Option<PathBuf>,
    /// Fixed region: auto (vertices that never move), none, or a JSON file of vertex
    /// indices; `paper:NOSE,FOREHEAD` applies the paper's 1.5 R rule.
    #[arg(long, default_value = "auto")]
    fixed: String,
    #[command(flatten)]
    energy: EnergyArgs,
    /// Largest per-vertex error, measured on the decoded file: absolute model units
    /// (0.01) or percent of the bounding-box diagonal (0.05%). The default, 0.05 %, is
    /// visually lossless on faces (about Draco's default 11-bit grid). `none` writes the
    /// paper's representation alone (basis and parameters, no residual) and reports its
    /// error.
    #[arg(long, default_value = "0.05%")]
    max_error: String,
    /// Parameter layout.
    #[arg(long, value_enum, default_value = "auto")]
    mode: ModeArg,
    /// How the basis reaches the decoder.
    #[arg(long, value_enum, default_value = "implicit")]
    basis: BasisArg,
    /// Let the file number the vertices its own way instead of keeping the source's order,
    /// as gltfpack does: the map from the source's order is no longer stored (ICT-FaceKit
    /// at 0.1 %: about 18 kB, a sixth of the file). For a file whose decoded mesh replaces
    /// the source's (`fxz decode out.fxz anim.glb`), not one that drives the source's own
    /// mesh (UVs, skin and other attributes stay in the source's order). `fxz verify`
    /// matches such a file's vertices to the source's by position and motion.
    #[arg(long)]
    reorder: bool,
    /// With --reorder: one decoded vertex per distinct trajectory. The copies of a vertex
    /// that a source keeps for its UV or normal seams move exactly alike, and the file
    /// carries positions only, so they are merged, as gltfpack merges a position-only
    /// mesh's duplicates (RobotExpressive: 1,742 vertices decoded as 511, MESH 95 bytes
    /// smaller). Leave it off when --order-out is to carry the seams' UVs.
    #[arg(long, requires = "reorder")]
    merge_copies: bool,
    /// With --reorder: write which source vertex each decoded vertex is, as JSON
    /// {"source_vertex": [...]}, one index per decoded vertex, so that the source's other
    /// attributes (UVs, normals, skin weights) can be put in the file's order.
    #[arg(long, value_name = "FILE", requires = "reorder")]
    order_out: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct PackArgs {
    /// Input .glb.
    input: PathBuf,
    /// Output .glb.
    output: PathBuf,
    /// The mesh to pack (name or index); default: the one with the most morph targets.
    #[arg(long)]
    mesh: Option<String>,
    /// Largest per-vertex error of every target at weight 1 (model units or % of the
    /// diagonal), measured on the decoded payload.
    #[arg(long, default_value = "0.05%")]
    max_error: String,
    /// Number of control points (default: the smallest file among 512 … 32).
    #[arg(long)]
    control_points: Option<usize>,
    /// Keep the NORMAL morph targets as they are (default: drop them too; loaders
    /// derive them from the decoded positions, `"normals": "derived"`).
    #[arg(long)]
    keep_normals: bool,
}

#[derive(clap::Args)]
struct DecodeArgs {
    /// Input .fxz.
    input: PathBuf,
    /// Output .glb, .pc2 or .mdd.
    output: PathBuf,
    /// The glb the .fxz was encoded from: write its asset with the decoded targets.
    #[arg(long)]
    template: Option<PathBuf>,
    /// With --template: the mesh that was encoded (name or index), as given to encode.
    #[arg(long)]
    mesh: Option<String>,
    /// Largest output to write (bytes; K, M, G suffixes). The size is computed from the
    /// file's counts before anything is decoded, so a small file declaring millions of
    /// frames is refused instead of filling the disk.
    #[arg(long, default_value = "4G")]
    max_output: String,
}

#[derive(clap::Args)]
struct InfoArgs {
    /// Input .fxz.
    input: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct VerifyArgs {
    /// Input .fxz.
    input: PathBuf,
    /// The original animation (.glb/.gltf/.pc2).
    #[arg(long)]
    against: PathBuf,
    /// Rest mesh for a PC2 original.
    #[arg(long)]
    rest: Option<PathBuf>,
    /// Fail (exit code 1) if the max error exceeds this (absolute or %).
    #[arg(long)]
    max_error: Option<String>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct CompareArgs {
    /// The reference animation (.glb/.gltf/.pc2, or an OBJ-sequence folder).
    reference: PathBuf,
    /// The animation to measure.
    candidate: PathBuf,
    /// Search radius for the correspondence (absolute, or % of the diagonal).
    #[arg(long, default_value = "0.1%")]
    radius: String,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct AnalyzeArgs {
    #[command(flatten)]
    input: InputArgs,
    /// Comma-separated control-point counts.
    #[arg(long, value_delimiter = ',', default_value = "16,47,128,256")]
    control_points: Vec<usize>,
    #[command(flatten)]
    energy: EnergyArgs,
    /// Area-weighted fit instead of the paper's unweighted one.
    #[arg(long)]
    area_weighted: bool,
    /// Print one JSON object per control-point count instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct BlendArgs {
    /// Input .fxz (expressions mode).
    input: PathBuf,
    /// NAME=WEIGHT pairs, comma separated; unnamed targets get 0.
    #[arg(long)]
    weights: String,
    /// JSON array of per-control-point factors.
    #[arg(long)]
    importance: Option<PathBuf>,
    /// Output .glb (a static mesh of the blended face) or .fxz (a one-target file).
    output: PathBuf,
}

#[derive(clap::Args)]
struct MuscleArgs {
    /// Muscle rig (JSON), or builtin:six.
    rig: String,
    /// Face mesh (.obj, or .glb/.gltf with morph targets: its rest pose).
    #[arg(long)]
    mesh: PathBuf,
    /// Landmarks (JSON): control points (named for rigs that use names), optional ES
    /// pair, nose tip and forehead.
    #[arg(long)]
    landmarks: PathBuf,
    /// A named expression of the rig, or `all`.
    #[arg(long)]
    expression: Option<String>,
    /// NAME=W pairs, W in [-1, 1], applied after --expression; muscles not named stay
    /// as the expression set them (relaxed without one).
    #[arg(long, default_value = "")]
    contract: String,
    #[command(flatten)]
    energy: EnergyArgs,
    /// Output .glb.
    output: PathBuf,
}

#[derive(clap::Args)]
struct CloneArgs {
    /// Source .fxz (expressions mode, encoded with --landmarks).
    input: PathBuf,
    /// Target face mesh (.obj, or .glb/.gltf: its rest pose).
    #[arg(long)]
    target: PathBuf,
    /// Source landmarks (JSON, spec/LANDMARKS.md).
    #[arg(long)]
    landmarks: PathBuf,
    /// Target landmarks (JSON), in correspondence with the source's.
    #[arg(long)]
    target_landmarks: PathBuf,
    #[command(flatten)]
    energy: EnergyArgs,
    /// Output .fxz for the target mesh.
    output: PathBuf,
}

#[derive(clap::Args)]
struct RenderArgs {
    /// Input .fxz.
    input: PathBuf,
    /// Frame to render (default 0).
    #[arg(long)]
    frame: Option<usize>,
    /// Time to render, seconds (instead of --frame).
    #[arg(long)]
    time: Option<f64>,
    /// Colour vertices by their error against --against (blue 0 → red at --scale).
    #[arg(long)]
    heatmap: bool,
    /// The original animation, for --heatmap.
    #[arg(long)]
    against: Option<PathBuf>,
    /// Error that maps to red (absolute or % of the diagonal; default: the frame's max).
    #[arg(long)]
    scale: Option<String>,
    /// Image width in pixels.
    #[arg(long, default_value_t = 512)]
    width: usize,
    /// Output .png.
    output: PathBuf,
}

#[derive(clap::Args)]
struct SynthArgs {
    /// Also write its MPEG-4 landmarks (for `fxz muscle builtin:six`) to this JSON file.
    #[arg(long)]
    landmarks: Option<PathBuf>,
    /// Output .glb.
    output: PathBuf,
}

fn main() -> ExitCode {
    install_signal_cleanup();
    // `fxz info x.fxz | head` closes stdout early; `println!` then panics. Exit quietly, as
    // Unix tools do on SIGPIPE, and keep the default report for every other panic.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.starts_with("failed printing to stdout") {
            std::process::exit(141);
        }
        default_hook(info);
    }));
    let cli = Cli::parse();
    QUIET.store(cli.quiet, std::sync::atomic::Ordering::Relaxed);
    let _ = REPORT.set(cli.report.clone());
    let data_out = match &cli.command {
        Command::Encode(EncodeArgs { output, .. })
        | Command::Decode(DecodeArgs { output, .. })
        | Command::Pack(PackArgs { output, .. }) => output.as_os_str() == "-",
        _ => false,
    };
    STDOUT_IS_DATA.store(data_out, std::sync::atomic::Ordering::Relaxed);
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("fxz: error: {e}");
            match e {
                // Bad arguments are usage errors, as clap's own (exit 2).
                Error::InvalidArgument(_) => ExitCode::from(2),
                _ => ExitCode::FAILURE,
            }
        }
    }
}

fn energy(e: &EnergyArgs) -> Result<Energy, Error> {
    let mass = match e.mass.as_str() {
        "voronoi" => MassKind::Voronoi,
        "barycentric" => MassKind::Barycentric,
        s => {
            return Err(Error::InvalidArgument(format!(
                "--mass must be voronoi or barycentric, not '{s}'"
            )));
        }
    };
    if !(e.ks >= 0.0 && e.kb >= 0.0 && e.ks + e.kb > 0.0) {
        return Err(Error::InvalidArgument(
            "--ks and --kb must be ≥ 0 and not both 0".into(),
        ));
    }
    Ok(Energy {
        ks: e.ks,
        kb: e.kb,
        mass,
    })
}

/// "0.01" (absolute) or "0.05%" (of the diagonal) as the encoder takes it: a percentage
/// stays a fraction of the diagonal, which the encoder bounds on the frames it blends anyway
/// (the CLI blending them all first cost ICT-FaceKit's encode 0.3 s).
fn parse_budget(s: &str) -> Result<(Option<f64>, Option<f64>), Error> {
    // A percentage is parsed against a unit diagonal: the fraction itself.
    let v = parse_error(s, 1.0)?;
    Ok(if s.ends_with('%') {
        (None, Some(v))
    } else {
        (Some(v), None)
    })
}

/// "0.01" (absolute) or "0.05%" (of the diagonal).
fn parse_error(s: &str, diag: f64) -> Result<f64, Error> {
    let bad = || {
        Error::InvalidArgument(format!(
            "--max-error '{s}': expected a number or a percentage like 0.05%"
        ))
    };
    let v = if let Some(p) = s.strip_suffix('%') {
        p.trim().parse::<f64>().map_err(|_| bad())? / 100.0 * diag
    } else {
        s.trim().parse::<f64>().map_err(|_| bad())?
    };
    if !(v > 0.0 && v.is_finite()) {
        // A number that parsed is not a positive bound (0 asks for more than f32 positions
        // can keep): say so, rather than that it is not a number.
        return Err(Error::InvalidArgument(format!(
            "--max-error '{s}': the bound must be positive and finite (`none` for the basis alone, no bound)"
        )));
    }
    Ok(v)
}

/// A JSON file, with errors naming it.
fn read_json(p: &Path) -> Result<serde_json::Value, Error> {
    let text = std::fs::read_to_string(p).map_err(|e| Error::Input {
        path: p.display().to_string(),
        message: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| Error::Input {
        path: p.display().to_string(),
        message: format!("invalid JSON: {e}"),
    })
}

/// Bytes of an input as a user would count them: a .gltf with its external buffers, an OBJ
/// sequence's .obj files, any other file alone (a PC2's rest mesh is not counted).
fn input_size(p: &Path) -> u64 {
    let len = |q: &Path| std::fs::metadata(q).map(|m| m.len()).unwrap_or(0);
    if p.is_dir() {
        return std::fs::read_dir(p)
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| e.path())
                    .filter(|q| has_ext(q, "obj"))
                    .map(|q| len(&q))
                    .sum()
            })
            .unwrap_or(0);
    }
    let mut total = len(p);
    if has_ext(p, "gltf") {
        if let Ok(j) = read_json(p) {
            for b in j["buffers"].as_array().into_iter().flatten() {
                if let Some(uri) = b["uri"].as_str().filter(|u| !u.starts_with("data:")) {
                    total += len(&p.parent().unwrap_or(Path::new(".")).join(uri));
                }
            }
        }
    }
    total
}

fn spinner(msg: &str) -> ProgressBar {
    if QUIET.load(std::sync::atomic::Ordering::Relaxed) {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new_spinner();
    pb.set_style(
        ProgressStyle::with_template("{spinner} {elapsed:>4} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    pb.enable_steady_tick(Duration::from_millis(120));
    pb.set_message(msg.to_string());
    pb
}

/// A name from a file, safe to print: control characters (terminal escape sequences among
/// them) are shown escaped, never sent to the terminal.
fn printable(s: &str) -> String {
    s.chars()
        .flat_map(|c| {
            if c.is_control() {
                c.escape_default().collect::<Vec<_>>()
            } else {
                vec![c]
            }
        })
        .collect()
}

/// Temporary files being written, removed by the signal handler: an interrupted long write
/// leaves nothing behind (kill -9 cannot be caught; the file is then a hidden `.fxz-*` that
/// no later run reuses).
static PENDING: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Installs the SIGINT/SIGTERM/SIGHUP handler that removes [`PENDING`] files and exits 130.
fn install_signal_cleanup() {
    let _ = ctrlc::set_handler(|| {
        if let Ok(p) = PENDING.lock() {
            for f in p.iter() {
                let _ = std::fs::remove_file(f);
            }
        }
        std::process::exit(130);
    });
}

/// Writes `bytes` to `path` so that OUT is never half-written and nothing else is touched:
/// an exclusively created temporary file with an unpredictable name in OUT's folder
/// (`O_EXCL`, no symlink followed), fsync, then a rename over OUT. OUT must be absent or a
/// regular file (not a symlink, device or FIFO), and not one of the inputs.
fn write_atomic(path: &Path, bytes: &[u8], inputs: &[&Path]) -> Result<(), Error> {
    write_atomic_with(path, inputs, |w| std::io::Write::write_all(w, bytes))
}

/// [`write_atomic`] for output produced piece by piece: `produce` streams into a buffered
/// temporary file, which replaces `path` only once everything is written and synced.
fn write_atomic_with(
    path: &Path,
    inputs: &[&Path],
    produce: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<(), Error> {
    use std::io::Write;
    if is_stdio(path) {
        let out = std::io::stdout();
        let mut w = std::io::BufWriter::new(out.lock());
        return produce(&mut w)
            .and_then(|_| w.flush())
            .map_err(|e| Error::input("<stdout>", e.to_string()));
    }
    let fail = |m: String| Error::Input {
        path: path.display().to_string(),
        message: m,
    };
    for i in inputs {
        if let (Ok(a), Ok(b)) = (std::fs::canonicalize(i), std::fs::canonicalize(path)) {
            if a == b {
                return Err(Error::InvalidArgument(format!(
                    "refusing to overwrite the input {}",
                    i.display()
                )));
            }
        }
    }
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => {
            return Err(fail(
                "exists and is not a regular file (a symlink, device, FIFO or folder): refusing to replace it".into(),
            ));
        }
        _ => {}
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut tmp = tempfile::Builder::new()
        .prefix(".fxz-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|e| {
            fail(format!(
                "cannot create a temporary file in {}: {e}",
                dir.display()
            ))
        })?;
    let tmp_path = tmp.path().to_path_buf();
    if let Ok(mut p) = PENDING.lock() {
        p.push(tmp_path.clone());
    }
    let res = {
        let mut w = std::io::BufWriter::with_capacity(1 << 20, tmp.as_file_mut());
        produce(&mut w).and_then(|_| w.flush())
    }
    .and_then(|_| tmp.as_file().sync_all())
    .map_err(|e| fail(format!("cannot write: {e}")))
    .and_then(|_| {
        tmp.persist(path)
            .map(|_| ())
            .map_err(|e| fail(format!("cannot write: {}", e.error)))
    });
    if let Ok(mut p) = PENDING.lock() {
        p.retain(|f| f != &tmp_path);
    }
    res
}

fn print_error(e: &ErrorReport) {
    say!(
        "error      max {:.4e} ({:.4}% of diagonal), p99 {:.4e} ({:.4}%), rms {:.4e} ({:.4}%), KG {:.5}%",
        e.max,
        100.0 * e.max_rel(),
        e.p99,
        100.0 * e.p99_rel(),
        e.rms,
        100.0 * e.rms_rel(),
        e.kg_percent
    );
}

fn print_report(r: &EncodeReport, input_bytes: u64, out: &Path) {
    say!("wrote      {} ({} bytes)", out.display(), r.file_bytes);
    say!(
        "mesh       {} vertices ({} welded), {} fixed, {} control points, {:?} mode, {:?} basis",
        r.vertices,
        r.welded,
        r.fixed,
        r.control_points,
        r.mode,
        r.basis
    );
    say!("animation  {} frames, {} targets", r.frames, r.targets);
    print_error(&r.error);
    for s in &r.sections {
        say!(
            "section    {:<4} {:>10} bytes (raw {:>10}){}",
            s.tag,
            s.stored_len,
            s.raw_len,
            if s.required { "" } else { "  optional" }
        );
    }
    // The input's size is unknown when it came from stdin.
    let vs_input = if input_bytes > 0 {
        format!(
            "{:.2}× smaller than the input ({input_bytes} bytes), ",
            input_bytes as f64 / r.file_bytes as f64
        )
    } else {
        String::new()
    };
    say!(
        "size       {} bytes: {vs_input}{:.2}× smaller than a raw float32 cache ({} bytes)",
        r.file_bytes,
        r.raw_f32_bytes as f64 / r.file_bytes as f64,
        r.raw_f32_bytes
    );
    say!(
        "paper      eq. 16 ratio m/n + m/(3E) = {:.5} (real ratio vs raw float32: {:.5})",
        r.eq16_ratio,
        r.file_bytes as f64 / r.raw_f32_bytes as f64
    );
    if r.trials.len() > 1 {
        for t in &r.trials {
            match (t.bytes, t.max_error) {
                // The lattice-mode file (no control points, spec §4.12).
                (Some(b), Some(e)) if t.control_points == 0 => {
                    say!("tried      lattice: {:>9} bytes, max error {:.4e}", b, e)
                }
                (Some(b), Some(e)) => say!(
                    "tried      m = {:>4}: {:>9} bytes, max error {:.4e}",
                    t.control_points,
                    b,
                    e
                ),
                _ => say!(
                    "tried      m = {:>4}: stopped, already no smaller than the best file",
                    t.control_points
                ),
            }
        }
    }
}

/// What every file of a batch is encoded with (the single-file options that make sense for
/// many files).
struct BatchSettings {
    control_points: Option<usize>,
    fixed: String,
    energy: Energy,
    max_error: String,
    mode: ModeArg,
    basis: BasisArg,
    reorder: bool,
    merge_copies: bool,
}

impl BatchSettings {
    /// The encoder's options for one file of diagonal `diag`; `single` allows the
    /// `--fixed` choices that name one file's vertices.
    fn options(&self, handles: Option<Vec<u32>>, single: bool) -> Result<EncodeOptions, Error> {
        let fixed = match self.fixed.as_str() {
            "auto" => FixedChoice::auto(),
            "none" => FixedChoice::None,
            s if !single => {
                return Err(Error::InvalidArgument(format!(
                    "--fixed {s} names one file's vertices: use auto or none in a batch"
                )));
            }
            s if s.starts_with("paper:") => {
                let v: Vec<u32> = s[6..]
                    .split(',')
                    .filter_map(|x| x.trim().parse().ok())
                    .collect();
                let [nose_tip, forehead] = v[..] else {
                    return Err(Error::InvalidArgument(
                        "--fixed paper:NOSE,FOREHEAD needs two vertex indices".into(),
                    ));
                };
                FixedChoice::Paper { nose_tip, forehead }
            }
            s => FixedChoice::Given(fxz::landmarks::read_indices(Path::new(s), "fixed")?),
        };
        let (max_error, max_error_of_diagonal) = match self.max_error.as_str() {
            "none" | "paper" => (None, None),
            s => parse_budget(s)?,
        };
        Ok(EncodeOptions {
            control_points: self.control_points,
            handles,
            fixed,
            energy: self.energy,
            max_error,
            max_error_of_diagonal,
            mode: match self.mode {
                ModeArg::Auto => None,
                ModeArg::Frames => Some(Mode::Frames),
                ModeArg::Expressions => Some(Mode::Expressions),
            },
            basis: match self.basis {
                BasisArg::Implicit => BasisKind::Implicit,
                BasisArg::Stored => BasisKind::Stored,
            },
            reorder: self.reorder,
            merge_copies: self.merge_copies,
            ..Default::default()
        })
    }
}

/// One row of the batch summary.
struct BatchRow {
    input: PathBuf,
    output: PathBuf,
    result: Result<(u64, EncodeReport, f64), Error>,
}

/// The inputs of a batch: files as given, folders expanded to their animation files.
fn batch_inputs(args: Vec<PathBuf>) -> Result<Vec<PathBuf>, Error> {
    let mut out = Vec::new();
    for a in args {
        if a.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(&a)
                .map_err(|e| Error::input(a.display().to_string(), e.to_string()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.is_file()
                        && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                            ["glb", "gltf", "pc2", "mdd"].contains(&e.to_ascii_lowercase().as_str())
                        })
                })
                .collect();
            if found.is_empty() {
                // A folder of .obj frames is one input (an OBJ sequence).
                found.push(a);
            }
            found.sort();
            out.extend(found);
        } else {
            out.push(a);
        }
    }
    Ok(out)
}

/// `fxz encode A B … --out-dir DIR`: every input on its own worker (as many as cores), one
/// progress bar, a summary table; a failure is reported and leaves no output behind.
fn encode_batch(
    template: &InputArgs,
    args: Vec<PathBuf>,
    dir: &Path,
    settings: &BatchSettings,
) -> Result<ExitCode, Error> {
    let inputs = batch_inputs(args)?;
    let mut outputs = Vec::with_capacity(inputs.len());
    let mut seen = std::collections::HashMap::new();
    for i in &inputs {
        let stem = i
            .file_stem()
            .map_or("out".into(), |s| s.to_string_lossy().into_owned());
        if let Some(prev) = seen.insert(stem.clone(), i.clone()) {
            return Err(Error::InvalidArgument(format!(
                "{} and {} would both be written to {}.fxz",
                prev.display(),
                i.display(),
                stem
            )));
        }
        outputs.push(dir.join(format!("{stem}.fxz")));
    }
    if !dir.is_dir() {
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::input(dir.display().to_string(), e.to_string()))?;
    }
    let pb = if QUIET.load(std::sync::atomic::Ordering::Relaxed) {
        ProgressBar::hidden()
    } else {
        let pb = ProgressBar::new(inputs.len() as u64);
        pb.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} {elapsed:>4} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb
    };
    let next = std::sync::atomic::AtomicUsize::new(0);
    let rows = std::sync::Mutex::new(Vec::<BatchRow>::new());
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(inputs.len())
        .max(1);
    std::thread::scope(|sc| {
        for _ in 0..workers {
            sc.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(input) = inputs.get(k) else { break };
                    let output = &outputs[k];
                    let t = std::time::Instant::now();
                    // A panic in one file is that file's failure, not the batch's.
                    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        encode_file(template, input, output, settings)
                    }))
                    .unwrap_or_else(|_| Err(Error::Solver("the encoder panicked".into())))
                    .map(|(bytes, report)| (bytes, report, t.elapsed().as_secs_f64()));
                    pb.set_message(input.display().to_string());
                    pb.inc(1);
                    if let Ok(mut r) = rows.lock() {
                        r.push(BatchRow {
                            input: input.clone(),
                            output: output.clone(),
                            result,
                        });
                    }
                }
            });
        }
    });
    pb.finish_and_clear();
    let mut rows = rows.into_inner().unwrap_or_default();
    rows.sort_by(|a, b| a.input.cmp(&b.input));
    let failed = rows.iter().filter(|r| r.result.is_err()).count();
    say!(
        "{:<40} {:>12} {:>10} {:>8} {:>10} {:>8}",
        "input",
        "input bytes",
        ".fxz bytes",
        "ratio",
        "max error",
        "seconds"
    );
    let mut json_rows = Vec::new();
    for r in &rows {
        match &r.result {
            Ok((inb, rep, secs)) => {
                let rel = 100.0 * rep.error.max / rep.error.diagonal.max(f64::MIN_POSITIVE);
                say!(
                    "{:<40} {:>12} {:>10} {:>8.2} {:>9.4}% {:>8.1}",
                    r.input.display().to_string(),
                    inb,
                    rep.file_bytes,
                    *inb as f64 / rep.file_bytes.max(1) as f64,
                    rel,
                    secs
                );
                json_rows.push(BatchFileJson::encoded(
                    r.input.display().to_string(),
                    r.output.display().to_string(),
                    *inb,
                    rep,
                    *secs,
                ));
            }
            Err(e) => {
                let msg = e.to_string();
                let name = r.input.display().to_string();
                if msg.contains(&name) {
                    eprintln!("fxz: error: {msg}");
                } else {
                    eprintln!("fxz: error: {name}: {msg}");
                }
                json_rows.push(BatchFileJson::failed(name, msg));
            }
        }
    }
    say!(
        "{} of {} files encoded into {}{}",
        rows.len() - failed,
        rows.len(),
        dir.display(),
        if failed > 0 {
            format!("; {failed} failed")
        } else {
            String::new()
        }
    );
    emit_report!("encode", BatchJson { files: json_rows }, false)?;
    Ok(if failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// One file of a batch: read, encode, write atomically; the input's size and the report.
fn encode_file(
    template: &InputArgs,
    input: &Path,
    output: &Path,
    settings: &BatchSettings,
) -> Result<(u64, EncodeReport), Error> {
    let args = InputArgs {
        input: input.to_path_buf(),
        rest: None,
        mesh: template.mesh.clone(),
        animation: template.animation.clone(),
        fps: template.fps,
    };
    let anim = args.read()?;
    let opts = settings.options(None, false)?;
    let (bytes, report) = encode(&anim, &opts, |_| {})?;
    write_atomic(output, &bytes, &[input])?;
    Ok((input_size(input), report))
}

fn run(cli: Cli) -> Result<ExitCode, Error> {
    match cli.command {
        Command::Encode(a) => encode_command(a),
        Command::Pack(a) => pack_command(a),
        Command::Decode(a) => decode_command(a),
        Command::Info(a) => info_command(a),
        Command::Verify(a) => verify_command(a),
        Command::Compare(a) => compare_command(a),
        Command::Analyze(a) => analyze_command(a),
        Command::Blend(a) => blend_command(a),
        Command::Muscle(a) => muscle_command(a),
        Command::Clone(a) => clone_command(a),
        Command::Render(a) => render_command(a),
        Command::Synth(a) => synth_command(a),
    }
}

/// `fxz encode`: one file, or a batch with `--out-dir`.
fn encode_command(a: EncodeArgs) -> Result<ExitCode, Error> {
    let settings = BatchSettings {
        control_points: a.control_points,
        fixed: a.fixed,
        energy: energy(&a.energy)?,
        max_error: a.max_error,
        mode: a.mode,
        basis: a.basis,
        reorder: a.reorder,
        merge_copies: a.merge_copies,
    };
    if let Some(dir) = a.out_dir {
        if a.order_out.is_some() {
            return Err(Error::InvalidArgument(
                "--order-out names one file's vertex order: encode that file on its own".into(),
            ));
        }
        if a.landmarks.is_some() {
            return Err(Error::InvalidArgument(
                "--landmarks names one file's vertices: encode that file on its own".into(),
            ));
        }
        let mut inputs = vec![a.input.input.clone(), a.output];
        inputs.extend(a.more);
        return encode_batch(&a.input, inputs, &dir, &settings);
    }
    if !a.more.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "{} extra arguments: several inputs need --out-dir DIR",
            a.more.len()
        )));
    }
    let pb = spinner(&format!("reading {}", a.input.input.display()));
    let anim = a.input.read()?;
    let handles = a
        .landmarks
        .as_deref()
        .map(|p| Landmarks::read(p).map(|l| l.control_points))
        .transpose()?;
    let opts = settings.options(handles, true)?;
    let start = std::time::Instant::now();
    let (bytes, report) = encode(&anim, &opts, |s| {
        if a.timings {
            pb.suspend(|| eprintln!("{:8.3} s  {s}", start.elapsed().as_secs_f64()));
        }
        pb.set_message(s.to_string());
    })?;
    if a.timings {
        eprintln!("{:8.3} s  done", start.elapsed().as_secs_f64());
    }
    pb.finish_and_clear();
    if let Some(path) = &a.order_out {
        // The identity when the encoder kept the order (a reordered file may coincide with
        // the source's order).
        let identity: Vec<u32>;
        let order = match &report.source_vertex {
            Some(order) => order,
            None => {
                identity = (0..anim.vertex_count() as u32).collect();
                &identity
            }
        };
        let json = fxz::report::VertexOrderJson {
            source_vertex: order,
        }
        .to_text();
        write_atomic(path, json.as_bytes(), &[&a.input.input, &a.output])?;
    }
    write_atomic(&a.output, &bytes, &[&a.input.input])?;
    let input_bytes = input_size(&a.input.input);
    for w in report.warnings.iter().take(5) {
        eprintln!("fxz: warning: {w}");
    }
    let body = EncodeJson::new(
        &report,
        a.output.display().to_string(),
        input_bytes,
        opts.budget(report.error.diagonal),
    );
    emit_report!("encode", body, a.json)?;
    if !a.json {
        print_report(&report, input_bytes, &a.output);
    }
    Ok(ExitCode::SUCCESS)
}

/// `fxz pack`: the asset's morph targets into an FXZ_morph_compression payload.
fn pack_command(a: PackArgs) -> Result<ExitCode, Error> {
    let bytes = read_file(&a.input)?;
    let name = a.input.display().to_string();
    let ropts = fxz::io::gltf::Options {
        mesh: a.mesh,
        mesh_space: true,
        ..Default::default()
    };
    let pb = spinner(&format!("reading {name}"));
    let dir = a.input.parent().filter(|_| !is_stdio(&a.input));
    let mut anim = fxz::io::gltf::parse(&bytes, dir, &name, &ropts)?;
    // The asset's own animations drive the weights: the payload holds the targets.
    if let fxz::io::Content::Targets { times, weights, .. } = &mut anim.content {
        times.clear();
        weights.clear();
    }
    let (max_error, max_error_of_diagonal) = parse_budget(&a.max_error)?;
    let opts = EncodeOptions {
        control_points: a.control_points,
        max_error,
        max_error_of_diagonal,
        mode: Some(Mode::Expressions),
        ..Default::default()
    };
    let (fxz_bytes, report) = encode(&anim, &opts, |s| pb.set_message(s.to_string()))?;
    pb.finish_and_clear();
    let normals = if a.keep_normals {
        fxz::pack::NormalTargets::Kept
    } else {
        fxz::pack::NormalTargets::Derived
    };
    let out = fxz::pack::pack(&bytes, &name, &ropts, &fxz_bytes, normals)?;
    write_atomic(&a.output, &out, &[&a.input])?;
    say!(
        "wrote {} ({} bytes, from {}: {} morph targets of {} vertices in a {}-byte {} payload; max error {:.4e} = {:.4} % of the diagonal)",
        a.output.display(),
        out.len(),
        bytes.len(),
        report.targets,
        report.vertices,
        fxz_bytes.len(),
        fxz::io::gltf::FXZ_EXTENSION,
        report.error.max,
        100.0 * report.error.max / report.error.diagonal.max(f64::MIN_POSITIVE)
    );
    Ok(ExitCode::SUCCESS)
}

/// `fxz decode`: a .fxz to glb (templated or not), PC2 or MDD; a packed glb back to plain.
fn decode_command(a: DecodeArgs) -> Result<ExitCode, Error> {
    let max_output = parse_size(&a.max_output)?;
    let (input, output) = (&a.input, &a.output);
    // stdout (`-`) gets a glb.
    let ext = if is_stdio(output) {
        "glb".to_string()
    } else {
        output
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase()
    };
    let bytes = read_file(input)?;
    let gopts = fxz::io::gltf::Options {
        mesh: a.mesh,
        ..Default::default()
    };
    if bytes.starts_with(b"glTF") {
        // A glb packed by `fxz pack`: restore its targets as plain float accessors.
        if ext != "glb" || a.template.is_some() {
            return Err(Error::InvalidArgument(
                "a packed .glb decodes to a .glb (no --template: it is its own template)".into(),
            ));
        }
        let out = fxz::pack::unpack(&bytes, &input.display().to_string(), &gopts)?;
        write_atomic(output, &out, &[input])?;
        say!(
            "wrote {} ({} bytes: {} with its {} targets decoded)",
            output.display(),
            out.len(),
            input.display(),
            fxz::io::gltf::FXZ_EXTENSION
        );
        return Ok(ExitCode::SUCCESS);
    }
    let too_big = |what: String| {
        Error::InvalidArgument(format!(
            "{}: {what}, more than --max-output {max_output} (a .pc2 holds frames more compactly)",
            input.display()
        ))
    };
    let cache = match (ext.as_str(), &a.template) {
        ("pc2", None) => Some(CacheFormat::Pc2),
        ("mdd", None) => Some(CacheFormat::Mdd),
        ("glb", _) => None,
        (_, Some(_)) => {
            return Err(Error::InvalidArgument(
                "--template needs a .glb output".into(),
            ));
        }
        _ => {
            return Err(Error::InvalidArgument(format!(
                "{}: output must be .glb, .pc2 or .mdd",
                output.display()
            )));
        }
    };
    // A cache's size follows from the header's counts: refuse before opening.
    if let Some(format) = cache {
        let info = fxz::decode::read_info(&bytes, &fxz::Limits::default())
            .map_err(|e| in_file(input, e))?;
        let (v, f) = (info.vertex_count, info.frame_count);
        let size = export::cache_size(format, v, f);
        if size > max_output {
            return Err(too_big(format!(
                "{v} vertices × {f} frames make a {size}-byte {ext}"
            )));
        }
    }
    let pb = spinner("opening (rebuilding the basis if implicit)");
    let dec = Decoder::new(&bytes).map_err(|e| in_file(input, e))?;
    pb.set_message("writing");
    let (written, what) = if let Some(format) = cache {
        // Streamed: one frame in memory at a time, however long the cache.
        write_atomic_with(output, &[input], |w| {
            export::write_cache(&dec, format, &mut { w })
        })?;
        let size = export::cache_size(format, dec.vertex_count(), dec.frame_count());
        (size, format!("{} frames", dec.frame_count()))
    } else if let Some(t) = &a.template {
        let tbytes = read_file(t)?;
        let dir = t.parent().filter(|_| !is_stdio(t));
        let out = export::templated_glb(&dec, &tbytes, dir, &t.display().to_string(), &gopts)?;
        write_atomic(output, &out, &[input, t])?;
        let what = format!(
            "{} with {} decoded targets",
            t.display(),
            dec.target_count()
        );
        (out.len() as u64, what)
    } else {
        let p = export::decoded_glb_size(&dec);
        if p > max_output {
            return Err(too_big(format!("the decoded glb would be about {p} bytes")));
        }
        let out = export::decoded_glb(&dec)?;
        write_atomic(output, &out, &[input])?;
        (out.len() as u64, format!("{} frames", dec.frame_count()))
    };
    pb.finish_and_clear();
    say!("wrote {} ({written} bytes, {what})", output.display());
    Ok(ExitCode::SUCCESS)
}

/// `fxz info`: the header and sections, without decoding.
fn info_command(a: InfoArgs) -> Result<ExitCode, Error> {
    let bytes = read_file(&a.input)?;
    let info = fxz::decode::read_info(&bytes, &fxz::Limits::default())
        .map_err(|e| in_file(&a.input, e))?;
    emit_report!("info", InfoJson::from(&info), a.json)?;
    if a.json {
        return Ok(ExitCode::SUCCESS);
    }
    let mass = if info.mass == 0 {
        "voronoi"
    } else {
        "barycentric"
    };
    say!(
        "{}: fxz {}.{}, {} bytes",
        a.input.display(),
        info.version.major,
        info.version.minor,
        info.file_bytes
    );
    say!(
        "mode {:?}, basis {:?}, residual {}",
        info.mode,
        info.basis_kind,
        if info.has_residual { "yes" } else { "no" }
    );
    say!(
        "{} vertices ({} welded), {} triangles, {} control points, {} fixed",
        info.vertex_count,
        info.welded_count,
        info.triangle_count,
        info.control_points,
        info.fixed_count
    );
    say!(
        "{} frames over {:.3} s, {} targets; ks {}, kb {}, mass {mass}",
        info.frame_count,
        info.duration,
        info.target_count,
        info.ks,
        info.kb
    );
    for s in &info.sections {
        say!(
            "  {:<4} {:>10} bytes stored, {:>10} raw{}",
            s.tag,
            s.stored_len,
            s.raw_len,
            if s.required { "" } else { " (optional)" }
        );
    }
    for c in &info.clips {
        say!(
            "clip       {} (keys {}..{}, {:.3} s to {:.3} s)",
            printable(&c.name),
            c.first_key,
            c.first_key + c.key_count,
            c.start,
            c.end
        );
    }
    if !info.names.is_empty() {
        let shown: Vec<String> = info.names.iter().map(|n| printable(n)).collect();
        say!("targets: {}", shown.join(", "));
    }
    if !info.default_weights.is_empty() {
        let shown: Vec<String> = info
            .default_weights
            .iter()
            .map(|w| format!("{w}"))
            .collect();
        say!(
            "default weights (the pose without animation): {}",
            shown.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `fxz verify`: the error of a .fxz against the original, at and between keys.
fn verify_command(a: VerifyArgs) -> Result<ExitCode, Error> {
    let bytes = read_file(&a.input)?;
    let dec = Decoder::new(&bytes).map_err(|e| in_file(&a.input, e))?;
    let anim = fxz::io::read(&a.against, a.rest.as_deref())?;
    let diag = anim.diagonal();
    let corr = fxz::compare::decoded_correspondence(&anim, &dec)?;
    let reordered = corr.map.iter().enumerate().any(|(r, &c)| r as u32 != c)
        || dec.vertex_count() != anim.vertex_count();
    let (err, between) = if reordered {
        (
            fxz::encode::measure_decoded_through(&anim, &dec, diag, &corr.map)?,
            fxz::encode::measure_between_keys_through(&anim, &dec, diag, &corr.map)?,
        )
    } else {
        (
            fxz::encode::measure_decoded(&anim, &dec, diag)?,
            fxz::encode::measure_between_keys(&anim, &dec, diag)?,
        )
    };
    let limit = a
        .max_error
        .as_deref()
        .map(|s| parse_error(s, diag))
        .transpose()?;
    let worst = between.map_or(err.max, |b| err.max.max(b.max));
    let body = VerifyJson {
        error: (&err).into(),
        between_keys: between.as_ref().map(Into::into),
        max_error_requested: limit,
        ok: limit.is_none_or(|l| worst <= l),
        reordered,
    };
    emit_report!("verify", body, a.json)?;
    if !a.json {
        if reordered {
            say!(
                "vertices   the file numbers them its own way (encoded with --reorder): each source vertex measured against the decoded vertex that follows it ({} beyond twice the rest grid's step)",
                corr.far
            );
        }
        print_error(&err);
        if let Some(b) = &between {
            say!(
                "between keys (halfway, played with the track's interpolation): max {:.4e} ({:.4} %)",
                b.max,
                100.0 * b.max / diag
            );
        }
    }
    match limit {
        Some(l) if !(worst <= l) => {
            eprintln!("fxz: error: max error {worst:.4e} exceeds {l:.4e}");
            Ok(ExitCode::from(3))
        }
        _ => Ok(ExitCode::SUCCESS),
    }
}

/// `fxz compare`: any two animations of one face, matched by rest position.
fn compare_command(a: CompareArgs) -> Result<ExitCode, Error> {
    let r = fxz::io::read(&a.reference, None)?;
    let c = fxz::io::read(&a.candidate, None)?;
    let radius = parse_error(&a.radius, r.diagonal())?;
    let pb = spinner("matching vertices");
    let corr = fxz::compare::correspond(&r, &c, radius)?;
    pb.set_message("measuring");
    let err = fxz::compare::compare(&r, &c, &corr)?;
    pb.finish_and_clear();
    let size = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let (sr, sc) = (size(&a.reference), size(&a.candidate));
    let body = CompareJson::new(
        (a.reference.display().to_string(), sr, r.vertex_count()),
        (a.candidate.display().to_string(), sc, c.vertex_count()),
        &corr,
        &err,
    );
    emit_report!("compare", body, a.json)?;
    if !a.json {
        say!(
            "{} vertices matched to {} candidate vertices ({} beyond the radius; largest rest distance {:.3e})",
            r.vertex_count(),
            c.vertex_count(),
            corr.far,
            corr.max_rest_distance
        );
        say!(
            "size: {sc} bytes vs {sr} (reference / candidate = {:.2})",
            sr as f64 / sc.max(1) as f64
        );
        print_error(&err);
    }
    Ok(ExitCode::SUCCESS)
}

/// `fxz analyze`: the paper's representation alone at several control-point counts.
fn analyze_command(a: AnalyzeArgs) -> Result<ExitCode, Error> {
    let anim = a.input.read()?;
    let opts = AnalyzeOptions {
        counts: a.control_points,
        energy: energy(&a.energy)?,
        area_weighted: a.area_weighted,
        ..Default::default()
    };
    let pb = spinner("analysing");
    let r = analyze(&anim, &opts, |s| pb.set_message(s.to_string()))?;
    pb.finish_and_clear();
    for w in r.warnings.iter().take(10) {
        eprintln!("fxz: warning: {w}");
    }
    if r.warnings.len() > 10 {
        eprintln!("fxz: ... and {} more warnings", r.warnings.len() - 10);
    }
    let name = a.input.input.display().to_string();
    emit_report!("analyze", AnalyzeJson::new(&name, &r), a.json)?;
    if a.json {
        return Ok(ExitCode::SUCCESS);
    }
    say!(
        "{name}: {} vertices ({} welded, {} fixed), {} frames, {} {} fitted, diagonal {:.4}",
        r.vertices,
        r.welded_vertices,
        r.fixed,
        r.frames,
        r.columns,
        if r.mode == Mode::Frames {
            "frames"
        } else {
            "targets"
        },
        r.diagonal
    );
    say!(
        "weld {:.3}s, operator+symbolic {:.3}s",
        r.weld_seconds,
        r.operator_seconds
    );
    say!(
        "{:>6} {:>9} {:>10} {:>10} {:>10}   {:>8} {:>8} {:>8} {:>8}",
        "m",
        "KG %",
        "rms/diag",
        "p99/diag",
        "max/diag",
        "select s",
        "basis s",
        "fit s",
        "meas s"
    );
    for row in &r.rows {
        say!(
            "{:>6} {:>9.4} {:>10.3e} {:>10.3e} {:>10.3e}   {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
            row.control_points,
            row.error.kg_percent,
            row.error.rms_rel(),
            row.error.p99_rel(),
            row.error.max_rel(),
            row.select_seconds,
            row.basis_seconds,
            row.fit_seconds,
            row.measure_seconds
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `NAME=W,…` pairs, each name looked up by `index` (which names what it searched in its
/// error); `flag` names the option in errors.
fn name_values<T>(
    list: &str,
    flag: &str,
    mut set: impl FnMut(&str, f64) -> Result<T, Error>,
) -> Result<(), Error> {
    for pair in list.split(',').filter(|p| !p.trim().is_empty()) {
        let (name, value) = pair
            .split_once('=')
            .ok_or_else(|| Error::InvalidArgument(format!("{flag}: '{pair}' is not NAME=VALUE")))?;
        let v: f64 = value
            .trim()
            .parse()
            .map_err(|_| Error::InvalidArgument(format!("{flag}: '{value}' is not a number")))?;
        set(name.trim(), v)?;
    }
    Ok(())
}

/// `fxz blend`: one pose from caller weights (eq. 7), optionally with an importance map.
fn blend_command(a: BlendArgs) -> Result<ExitCode, Error> {
    let bytes = read_file(&a.input)?;
    let dec = Decoder::new(&bytes).map_err(|e| in_file(&a.input, e))?;
    let names = dec.target_names();
    let mut w = vec![0.0f64; dec.target_count()];
    name_values(&a.weights, "--weights", |name, v| {
        let j = names
            .iter()
            .position(|n| n == name)
            .or_else(|| name.parse::<usize>().ok().filter(|&j| j < w.len()))
            .ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "--weights: no target '{name}' (targets: {})",
                    names.join(", ")
                ))
            })?;
        w[j] = v;
        Ok(())
    })?;
    let imp = a
        .importance
        .as_deref()
        .map(|p| {
            serde_json::from_value::<Vec<f64>>(read_json(p)?).map_err(|e| {
                Error::input(
                    p.display().to_string(),
                    format!("expected a JSON array of numbers: {e}"),
                )
            })
        })
        .transpose()?;
    let pos = fxz::blend::blend_parameters(&dec, &w, imp.as_deref())?;
    if has_ext(&a.output, "fxz") {
        let (out, worst) = fxz::blend::blend_file(&dec, &w, imp.as_deref(), "blend")?;
        write_atomic(&a.output, &out, &[&a.input])?;
        say!(
            "wrote {} ({} bytes; max deviation from the exact blend {:.3e}, {:.5}% of the diagonal)",
            a.output.display(),
            out.len(),
            worst,
            100.0 * worst / dec.diagonal().max(f64::MIN_POSITIVE)
        );
        return Ok(ExitCode::SUCCESS);
    }
    let glb = export::pose_glb(&dec, &pos)?;
    write_atomic(&a.output, &glb, &[&a.input])?;
    say!("wrote {} ({} bytes)", a.output.display(), glb.len());
    Ok(ExitCode::SUCCESS)
}

/// `fxz muscle`: a face posed by a muscle rig (paper section 6).
fn muscle_command(a: MuscleArgs) -> Result<ExitCode, Error> {
    let (rest, tris) = read_mesh(&a.mesh)?;
    let lm = Landmarks::read(&a.landmarks)?;
    let face = MuscleFace::new(&rest, &tris, &lm, energy(&a.energy)?)?;
    if !face.fapu_measured {
        eprintln!(
            "fxz: note: no \"es\" pair or named eye corners in {}; FAPU = diagonal / 10",
            a.landmarks.display()
        );
    }
    let rig_json = if a.rig == "builtin:six" {
        serde_json::from_str(fxz::muscle::PRESET_SIX)
            .map_err(|e| Error::InvalidArgument(format!("built-in rig: {e}")))?
    } else {
        read_json(Path::new(&a.rig))?
    };
    let rig = face
        .rig(&rig_json, &lm)
        .map_err(|e| Error::input(a.rig.clone(), e.to_string()))?;
    let exprs: Vec<String> = match a.expression.as_deref() {
        Some("all") => rig.expressions.iter().map(|(n, _)| n.clone()).collect(),
        Some(e) => vec![e.to_string()],
        None => Vec::new(),
    };
    if exprs.is_empty() && a.contract.trim().is_empty() {
        return Err(Error::InvalidArgument(
            "give --expression NAME (or all) or --contract NAME=W".into(),
        ));
    }
    let mut poses = Vec::new();
    let mut still = std::collections::BTreeSet::new();
    let named = exprs.iter().map(Some);
    for e in named.chain(exprs.is_empty().then_some(None)) {
        let mut w = match e {
            Some(e) => rig.expression(e)?,
            None => vec![0.0f64; rig.muscles.len()],
        };
        name_values(&a.contract, "--contract", |name, v| {
            rig.set(&mut w, name, v)
        })?;
        let (d, unregistered) = face.pose(&rig, &w)?;
        still.extend(unregistered);
        poses.push((e.cloned().unwrap_or_else(|| "contraction".into()), d));
    }
    if !still.is_empty() {
        eprintln!(
            "fxz: note: {} of {} control points are registered with no muscle and stay still",
            still.len(),
            face.control_points.len()
        );
    }
    let glb = face.glb(&poses)?;
    write_atomic(&a.output, &glb, &[&a.mesh, Path::new(&a.rig), &a.landmarks])?;
    say!(
        "wrote {} ({} bytes; {} expression(s); FAPU {:.4})",
        a.output.display(),
        glb.len(),
        poses.len(),
        face.fapu
    );
    Ok(ExitCode::SUCCESS)
}

/// `fxz clone`: a source face's expressions onto another face (paper section 5).
fn clone_command(a: CloneArgs) -> Result<ExitCode, Error> {
    let bytes = read_file(&a.input)?;
    let dec = Decoder::new(&bytes).map_err(|e| in_file(&a.input, e))?;
    let (trest, ttris) = read_mesh(&a.target)?;
    let src_lm = Landmarks::read(&a.landmarks)?;
    let tgt_lm = Landmarks::read(&a.target_landmarks)?;
    let en = energy(&a.energy)?;
    let (anim, handles, ratio) =
        fxz::clone::clone_with_landmarks(&dec, &src_lm, (&trest, &ttris, &tgt_lm), en)?;
    let opts = EncodeOptions {
        handles: Some(handles),
        fixed: FixedChoice::None,
        energy: en,
        max_error: Some(1e-4 * anim.diagonal()),
        ..Default::default()
    };
    let (out, report) = encode(&anim, &opts, |_| {})?;
    write_atomic(&a.output, &out, &[&a.input, &a.target])?;
    say!(
        "wrote {} ({} bytes, {} targets on {} vertices; FAPU ratio {ratio:.4})",
        a.output.display(),
        out.len(),
        report.targets,
        report.vertices
    );
    Ok(ExitCode::SUCCESS)
}

/// `fxz render`: a PNG of one decoded frame, optionally its error map.
fn render_command(a: RenderArgs) -> Result<ExitCode, Error> {
    if !(16..=8192).contains(&a.width) {
        return Err(Error::InvalidArgument(
            "--width must be in 16..=8192".into(),
        ));
    }
    let bytes = read_file(&a.input)?;
    let dec = Decoder::new(&bytes).map_err(|e| in_file(&a.input, e))?;
    let mut pos = vec![0.0f32; dec.vertex_count() * 3];
    let f = a.frame.unwrap_or(0);
    match a.time {
        Some(t) => dec.sample(t, &mut pos)?,
        None => dec.decode_frame(f, &mut pos)?,
    }
    let values = if a.heatmap {
        let orig = a
            .against
            .as_ref()
            .ok_or_else(|| Error::InvalidArgument("--heatmap needs --against ORIG".into()))?;
        let anim = fxz::io::read(orig, None)?;
        if anim.vertex_count() != dec.vertex_count() || f >= anim.frame_count().max(1) {
            return Err(Error::InvalidArgument(format!(
                "{} does not match {} (vertex or frame count)",
                orig.display(),
                a.input.display()
            )));
        }
        let want = if anim.frame_count() > 0 {
            anim.frame_positions(f)
        } else {
            anim.rest.iter().flatten().copied().collect()
        };
        let err = fxz::render::error_values(&dec, &pos, &want)?;
        let s = match &a.scale {
            Some(s) => parse_error(s, anim.diagonal())?,
            None => err.iter().copied().fold(0.0, f64::max),
        };
        Some((err, s))
    } else {
        None
    };
    let img = fxz::render::render_decoded(
        &dec,
        &pos,
        a.width,
        values.as_ref().map(|(v, s)| (&v[..], *s)),
    )?;
    write_atomic(&a.output, &img.png()?, &[&a.input])?;
    let (w, h) = (img.width, img.height);
    match values {
        Some((_, s)) => say!(
            "wrote {} ({w}×{h}; red = error {s:.4e})",
            a.output.display()
        ),
        None => say!("wrote {} ({w}×{h})", a.output.display()),
    }
    Ok(ExitCode::SUCCESS)
}

/// `fxz synth`: the embedded synthetic face (and its landmarks).
fn synth_command(a: SynthArgs) -> Result<ExitCode, Error> {
    let face = fxz::synth::face();
    let bytes = fxz::io::glb::from_animation(&face)?;
    write_atomic(&a.output, &bytes, &[])?;
    if let Some(l) = a.landmarks {
        write_atomic(&l, fxz::synth::face_landmarks_json().as_bytes(), &[])?;
        say!("wrote {}", l.display());
    }
    say!(
        "wrote {} ({} bytes, {} vertices, {} frames)",
        a.output.display(),
        bytes.len(),
        face.vertex_count(),
        face.frame_count()
    );
    Ok(ExitCode::SUCCESS)
}

/// Rest positions and triangles of an OBJ, or of a glb/gltf's morph-target mesh.
type Mesh = (Vec<[f64; 3]>, Vec<[u32; 3]>);

fn has_ext(p: &Path, ext: &str) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext))
}

fn read_mesh(p: &Path) -> Result<Mesh, Error> {
    if has_ext(p, "obj") {
        let m = fxz::io::obj::read(p)?;
        Ok((m.positions, m.triangles))
    } else {
        let a = fxz::io::read(p, None)?;
        Ok((a.rest, a.triangles))
    }
}

/// Most bytes read from stdin (`-`): the largest input fxz reads from a file too.
const MAX_STDIN_BYTES: u64 = 1 << 30;

fn is_stdio(p: &Path) -> bool {
    p.as_os_str() == "-"
}

fn read_file(p: &Path) -> Result<Vec<u8>, Error> {
    if is_stdio(p) {
        use std::io::Read;
        let mut b = Vec::new();
        std::io::stdin()
            .lock()
            .take(MAX_STDIN_BYTES + 1)
            .read_to_end(&mut b)
            .map_err(|e| Error::input("<stdin>", e.to_string()))?;
        if b.len() as u64 > MAX_STDIN_BYTES {
            return Err(Error::input(
                "<stdin>",
                format!("more than {MAX_STDIN_BYTES} bytes"),
            ));
        }
        return Ok(b);
    }
    std::fs::read(p).map_err(|e| Error::Input {
        path: p.display().to_string(),
        message: e.to_string(),
    })
}

fn in_file(p: &Path, e: Error) -> Error {
    Error::Input {
        path: p.display().to_string(),
        message: e.to_string(),
    }
}

/// Parses a byte count: digits with an optional K, M or G (binary) suffix.
fn parse_size(s: &str) -> Result<u64, Error> {
    let t = s.trim();
    let (num, mul) = match t.chars().last().map(|c| c.to_ascii_uppercase()) {
        Some('K') => (&t[..t.len() - 1], 1u64 << 10),
        Some('M') => (&t[..t.len() - 1], 1 << 20),
        Some('G') => (&t[..t.len() - 1], 1 << 30),
        _ => (t, 1),
    };
    num.parse::<u64>()
        .ok()
        .and_then(|n| n.checked_mul(mul))
        .ok_or_else(|| {
            Error::InvalidArgument(format!(
                "--max-output: {s:?} is not a byte count (digits with an optional K, M or G)"
            ))
        })
}

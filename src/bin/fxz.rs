//! The `fxz` command-line tool. All printing happens here; the library never prints.

use clap::{Parser, Subcommand, ValueEnum};
use fxz::analysis::{AnalyzeOptions, analyze};
use fxz::encode::{EncodeOptions, EncodeReport, FixedChoice, encode};
use fxz::fit::metrics::ErrorReport;
use fxz::mesh::operator::{Energy, MassKind};
use fxz::model::{BasisKind, Mode};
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

/// The version of the JSON reports' layout; bumped when a field changes meaning or goes.
const REPORT_SCHEMA: &str = "fxz-report/1";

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

/// Emits a JSON report: printed with --json, written to --report FILE when given; both carry
/// the schema version, the generator and the command.
fn emit_json(command: &str, mut o: serde_json::Value, print: bool) -> Result<(), Error> {
    if let Some(m) = o.as_object_mut() {
        m.insert("schema".into(), serde_json::json!(REPORT_SCHEMA));
        m.insert(
            "generator".into(),
            serde_json::json!(concat!("fxz ", env!("CARGO_PKG_VERSION"))),
        );
        m.insert("command".into(), serde_json::json!(command));
    }
    if print {
        if STDOUT_IS_DATA.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!("{o}");
        } else {
            println!("{o}");
        }
    }
    if let Some(Some(path)) = REPORT.get() {
        let text = format!("{o}\n");
        write_atomic(path, text.as_bytes(), &[])?;
    }
    Ok(())
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    /// Morph targets → expressions mode; vertex caches → frames mode.
    Auto,
    /// One parameter set per frame.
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
    Encode {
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
        /// Number of control points (default: with --max-error, the smallest file found by
        /// trying 512, 256, 128, 64, 32 in turn until the file grows; without, 128).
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
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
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
    Pack {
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
    },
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
    Decode {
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
    },
    /// Show what a .fxz file holds: header, sections and sizes, target names.
    Info {
        /// Input .fxz.
        input: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Decode a .fxz file and measure its error against the original animation.
    Verify {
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
    },
    /// Measure one animation against another whose vertices may be numbered differently
    /// (another tool's output, e.g. `gltfpack -cc`, or a decoded glb), in the same metrics
    /// as `fxz verify`.
    ///
    /// Each reference vertex is matched to the candidate vertex within --radius of its rest
    /// position whose motion is closest; the candidate is sampled at the reference's key
    /// times.
    ///
    /// Example: fxz compare facecap_plain.glb facecap_gltfpack.glb
    Compare {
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
    },
    /// Fit the paper's representation (basis + parameters, no residual) for several
    /// control-point counts and report the error of each, with stage timings.
    ///
    /// Example: fxz analyze face.glb --control-points 16,47,128,256 --json
    Analyze {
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
    },
    /// Blend an expressions-mode file's targets into one face (paper eq. 7) and write it as
    /// a glb (a static mesh) or a .fxz (one target named "blend" over the same mesh and
    /// control points, so decode, render and clone work on it).
    ///
    /// Weights are given by target name (or index) and are not clamped. An importance map
    /// (JSON array, one factor per control point) attenuates control points individually.
    ///
    /// Example: fxz blend face.fxz --weights jawOpen=0.6,smile_L=1 blended.glb
    Blend {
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
    },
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
    Muscle {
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
    },
    /// Clone a face's expressions onto another face mesh (paper section 5) as a new .fxz.
    ///
    /// The source must be an expressions-mode file encoded with --landmarks SRC.json; the
    /// target landmarks list the corresponding vertices of the target mesh in the same order.
    /// Parameters are normalised by FAPU (the "es" pairs) and aligned between the two faces.
    ///
    /// Example: fxz clone ict.fxz --target other.obj --landmarks ict.json --target-landmarks other.json other.fxz
    Clone {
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
    },
    /// Render a frame of a .fxz file to a PNG (shaded, camera on +z looking at the face),
    /// optionally coloured by the per-vertex error against the original.
    ///
    /// Example: fxz render face.fxz --frame 120 --heatmap --against face.glb err.png
    Render {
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
    },
    /// Write the built-in synthetic face animation (the embedded default in corpora/).
    Synth {
        /// Also write its MPEG-4 landmarks (for `fxz muscle builtin:six`) to this JSON file.
        #[arg(long)]
        landmarks: Option<PathBuf>,
        /// Output .glb.
        output: PathBuf,
    },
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
        Command::Encode { output, .. }
        | Command::Decode { output, .. }
        | Command::Pack { output, .. } => output.as_os_str() == "-",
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
        return Err(bad());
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

fn read_indices(path: &Path, key: &str) -> Result<Vec<u32>, Error> {
    indices_in(path, &read_json(path)?, key)
}

/// Vertex indices of `v` (a bare array, or the array under `key`; entries a number or an
/// object with "vertex"); errors name `path` and the entry.
fn indices_in(path: &Path, v: &serde_json::Value, key: &str) -> Result<Vec<u32>, Error> {
    let name = path.display().to_string();
    let arr = if v.is_array() { v } else { &v[key] };
    let arr = arr.as_array().ok_or_else(|| Error::Input {
        path: name.clone(),
        message: format!("expected an array or an object with \"{key}\""),
    })?;
    arr.iter()
        .enumerate()
        .map(|(i, x)| {
            let x = if x.is_object() { &x["vertex"] } else { x };
            x.as_u64()
                .filter(|&u| u <= u32::MAX as u64)
                .map(|u| u as u32)
                .ok_or_else(|| Error::Input {
                    path: name.clone(),
                    message: format!("entry {i} is not a vertex index"),
                })
        })
        .collect()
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

/// A landmarks file (spec/LANDMARKS.md), read and parsed once.
struct Landmarks {
    path: PathBuf,
    json: serde_json::Value,
    /// Control points, file vertex indices, in order.
    control_points: Vec<u32>,
    /// Named control points → file vertex.
    names: std::collections::HashMap<String, u32>,
}

impl Landmarks {
    fn read(path: &Path) -> Result<Landmarks, Error> {
        let json = read_json(path)?;
        Ok(Landmarks {
            control_points: indices_in(path, &json, "control_points")?,
            names: names_in(path, &json)?,
            path: path.to_path_buf(),
            json,
        })
    }

    /// A face's FAPU from its landmarks file (spec/LANDMARKS.md): the unit named by "fapu"
    /// (default ES), ES on the "es" pair when one is given, otherwise measured between the named
    /// landmarks the unit needs. `None` when the file gives neither (and names no unit).
    fn fapu(&self, positions: &[[f64; 3]]) -> Result<Option<f64>, Error> {
        let (path, j) = (&self.path, &self.json);
        let bad = |message: String| Error::Input {
            path: path.display().to_string(),
            message,
        };
        let named_unit = j["fapu"].as_str();
        let unit: fxz::clone::FapuUnit = named_unit
            .unwrap_or("ES")
            .parse()
            .map_err(|e: Error| bad(e.to_string()))?;
        let vert = |v: &serde_json::Value| -> Result<[f64; 3], Error> {
            v.as_u64()
                .and_then(|i| positions.get(i as usize).copied())
                .ok_or_else(|| bad(format!("\"es\" entry {v} is not a vertex of the mesh")))
        };
        if unit == fxz::clone::FapuUnit::Es {
            if let Some(es) = j["es"].as_array() {
                if es.len() != 2 {
                    return Err(bad("\"es\" must list two vertices".into()));
                }
                let (p, q) = (vert(&es[0])?, vert(&es[1])?);
                let d = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt();
                return Ok(Some(d));
            }
        }
        let point = |n: &str| {
            self.names
                .get(n)
                .and_then(|&v| positions.get(v as usize).copied())
        };
        match fxz::clone::fapu(unit, point) {
            Ok(d) => Ok(Some(d)),
            Err(e) if named_unit.is_some() => Err(bad(e.to_string())),
            Err(_) => Ok(None),
        }
    }
}

/// Landmark names (`{"vertex": V, "name": N}` entries of "control_points") → file vertex.
fn names_in(
    path: &Path,
    v: &serde_json::Value,
) -> Result<std::collections::HashMap<String, u32>, Error> {
    let mut out = std::collections::HashMap::new();
    if let Some(arr) = v["control_points"].as_array() {
        for (i, e) in arr.iter().enumerate() {
            if let Some(name) = e["name"].as_str() {
                let vert = e["vertex"]
                    .as_u64()
                    .filter(|&u| u <= u32::MAX as u64)
                    .ok_or_else(|| Error::Input {
                        path: path.display().to_string(),
                        message: format!("entry {i} ('{name}') has no vertex index"),
                    })?;
                if out.insert(name.to_string(), vert as u32).is_some() {
                    return Err(Error::Input {
                        path: path.display().to_string(),
                        message: format!("entry {i}: the name '{name}' is used twice"),
                    });
                }
            }
        }
    }
    Ok(out)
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

fn error_json(e: &ErrorReport) -> serde_json::Value {
    serde_json::json!({
        "rms": e.rms, "max": e.max, "p99": e.p99, "kg_percent": e.kg_percent,
        "rms_rel": e.rms_rel(), "max_rel": e.max_rel(), "p99_rel": e.p99_rel(), "diagonal": e.diagonal,
    })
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
            say!(
                "tried      m = {:>4}: {:>9} bytes, max error {:.4e}",
                t.control_points,
                t.bytes,
                t.max_error
            );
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
                json_rows.push(serde_json::json!({"input": r.input.display().to_string(), "output": r.output.display().to_string(),
                    "input_bytes": inb, "file_bytes": rep.file_bytes, "max_error": rep.error.max, "max_error_rel": rep.error.max_rel(), "seconds": secs, "ok": true}));
            }
            Err(e) => {
                let msg = e.to_string();
                let name = r.input.display().to_string();
                if msg.contains(&name) {
                    eprintln!("fxz: error: {msg}");
                } else {
                    eprintln!("fxz: error: {name}: {msg}");
                }
                json_rows.push(serde_json::json!({"input": r.input.display().to_string(), "ok": false, "error": e.to_string()}));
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
    if reporting() {
        emit_json("encode", serde_json::json!({"files": json_rows}), false)?;
    }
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
    let diag = anim.diagonal();
    let fixed = match settings.fixed.as_str() {
        "auto" => FixedChoice::Auto(fxz::solve::select::DEFAULT_FIXED_TOLERANCE),
        "none" => FixedChoice::None,
        s => {
            return Err(Error::InvalidArgument(format!(
                "--fixed {s} names one file's vertices: use auto or none in a batch"
            )));
        }
    };
    let opts = EncodeOptions {
        control_points: settings.control_points,
        fixed,
        energy: settings.energy,
        max_error: match settings.max_error.as_str() {
            "none" | "paper" => None,
            s => Some(parse_error(s, diag)?),
        },
        mode: match settings.mode {
            ModeArg::Auto => None,
            ModeArg::Frames => Some(Mode::Frames),
            ModeArg::Expressions => Some(Mode::Expressions),
        },
        basis: match settings.basis {
            BasisArg::Implicit => BasisKind::Implicit,
            BasisArg::Stored => BasisKind::Stored,
        },
        ..Default::default()
    };
    let (bytes, report) = encode(&anim, &opts, |_| {})?;
    write_atomic(output, &bytes, &[input])?;
    Ok((input_size(input), report))
}

fn run(cli: Cli) -> Result<ExitCode, Error> {
    match cli.command {
        Command::Encode {
            input,
            output,
            more,
            out_dir,
            control_points,
            landmarks,
            fixed,
            energy: en,
            max_error,
            mode,
            basis,
            json,
        } => {
            if let Some(dir) = out_dir {
                let mut inputs = vec![input.input.clone(), output];
                inputs.extend(more);
                let settings = BatchSettings {
                    control_points,
                    fixed,
                    energy: energy(&en)?,
                    max_error,
                    mode,
                    basis,
                };
                if landmarks.is_some() {
                    return Err(Error::InvalidArgument(
                        "--landmarks names one file's vertices: encode that file on its own".into(),
                    ));
                }
                return encode_batch(&input, inputs, &dir, &settings);
            }
            if !more.is_empty() {
                return Err(Error::InvalidArgument(format!(
                    "{} extra arguments: several inputs need --out-dir DIR",
                    more.len()
                )));
            }
            let pb = spinner(&format!("reading {}", input.input.display()));
            let anim = input.read()?;
            let diag = anim.diagonal();
            let fixed = match fixed.as_str() {
                "auto" => FixedChoice::Auto(fxz::solve::select::DEFAULT_FIXED_TOLERANCE),
                "none" => FixedChoice::None,
                s if s.starts_with("paper:") => {
                    let v: Vec<u32> = s[6..]
                        .split(',')
                        .filter_map(|x| x.trim().parse().ok())
                        .collect();
                    if v.len() != 2 {
                        return Err(Error::InvalidArgument(
                            "--fixed paper:NOSE,FOREHEAD needs two vertex indices".into(),
                        ));
                    }
                    FixedChoice::Paper {
                        nose_tip: v[0],
                        forehead: v[1],
                    }
                }
                s => FixedChoice::Given(read_indices(Path::new(s), "fixed")?),
            };
            let opts = EncodeOptions {
                control_points,
                handles: landmarks
                    .as_deref()
                    .map(|p| read_indices(p, "control_points"))
                    .transpose()?,
                fixed,
                energy: energy(&en)?,
                max_error: match max_error.as_str() {
                    "none" | "paper" => None,
                    s => Some(parse_error(s, diag)?),
                },
                mode: match mode {
                    ModeArg::Auto => None,
                    ModeArg::Frames => Some(Mode::Frames),
                    ModeArg::Expressions => Some(Mode::Expressions),
                },
                basis: match basis {
                    BasisArg::Implicit => BasisKind::Implicit,
                    BasisArg::Stored => BasisKind::Stored,
                },
                ..Default::default()
            };
            let (bytes, report) = encode(&anim, &opts, |s| pb.set_message(s.to_string()))?;
            pb.finish_and_clear();
            write_atomic(&output, &bytes, &[&input.input])?;
            let input_bytes = input_size(&input.input);
            for w in report.warnings.iter().take(5) {
                eprintln!("fxz: warning: {w}");
            }
            if json || reporting() {
                let o = serde_json::json!({
                    "output": output.display().to_string(),
                    "vertices": report.vertices, "welded": report.welded, "fixed": report.fixed,
                    "control_points": report.control_points, "frames": report.frames, "targets": report.targets,
                    "mode": format!("{:?}", report.mode).to_lowercase(), "basis": format!("{:?}", report.basis).to_lowercase(),
                    "error": error_json(&report.error),
                    "max_error_requested": opts.max_error,
                    "file_bytes": report.file_bytes, "input_bytes": input_bytes, "raw_f32_bytes": report.raw_f32_bytes,
                    "eq16_ratio": report.eq16_ratio,
                    "sections": report.sections.iter().map(|s| serde_json::json!({"tag": s.tag, "stored": s.stored_len, "raw": s.raw_len})).collect::<Vec<_>>(),
                    "trials": report.trials.iter().map(|t| serde_json::json!({"control_points": t.control_points, "bytes": t.bytes, "max_error": t.max_error})).collect::<Vec<_>>(),
                });
                emit_json("encode", o, json)?;
            }
            if !json {
                print_report(&report, input_bytes, &output);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Pack {
            input,
            output,
            mesh,
            max_error,
            control_points,
            keep_normals,
        } => {
            let bytes = read_file(&input)?;
            let name = input.display().to_string();
            let ropts = fxz::io::gltf::Options {
                mesh,
                mesh_space: true,
                ..Default::default()
            };
            let pb = spinner(&format!("reading {name}"));
            let dir = input.parent().filter(|_| !is_stdio(&input));
            let mut anim = fxz::io::gltf::parse(&bytes, dir, &name, &ropts)?;
            // The asset's own animations drive the weights: the payload holds the targets.
            if let fxz::io::Content::Targets { times, weights, .. } = &mut anim.content {
                times.clear();
                weights.clear();
            }
            let diag = anim.diagonal();
            let opts = EncodeOptions {
                control_points,
                max_error: Some(parse_error(&max_error, diag)?),
                mode: Some(Mode::Expressions),
                ..Default::default()
            };
            let (fxz_bytes, report) = encode(&anim, &opts, |s| pb.set_message(s.to_string()))?;
            pb.finish_and_clear();
            let normals = if keep_normals {
                fxz::pack::NormalTargets::Kept
            } else {
                fxz::pack::NormalTargets::Derived
            };
            let out = fxz::pack::pack(&bytes, &name, &ropts, &fxz_bytes, normals)?;
            write_atomic(&output, &out, &[&input])?;
            say!(
                "wrote {} ({} bytes, from {}: {} morph targets of {} vertices in a {}-byte {} payload; max error {:.4e} = {:.4} % of the diagonal)",
                output.display(),
                out.len(),
                bytes.len(),
                report.targets,
                report.vertices,
                fxz_bytes.len(),
                fxz::io::gltf::FXZ_EXTENSION,
                report.error.max,
                100.0 * report.error.max / diag.max(f64::MIN_POSITIVE)
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Decode {
            input,
            output,
            template,
            mesh,
            max_output,
        } => {
            let max_output = parse_size(&max_output)?;
            // stdout (`-`) gets a glb.
            let ext = if is_stdio(&output) {
                "glb".to_string()
            } else {
                output
                    .extension()
                    .and_then(|e| e.to_str())
                    .unwrap_or("")
                    .to_ascii_lowercase()
            };
            let bytes = read_file(&input)?;
            if bytes.starts_with(b"glTF") {
                // A glb packed by `fxz pack`: restore its targets as plain float accessors.
                if ext != "glb" || template.is_some() {
                    return Err(Error::InvalidArgument(
                        "a packed .glb decodes to a .glb (no --template: it is its own template)"
                            .into(),
                    ));
                }
                let opts = fxz::io::gltf::Options {
                    mesh,
                    ..Default::default()
                };
                let out = fxz::pack::unpack(&bytes, &input.display().to_string(), &opts)?;
                write_atomic(&output, &out, &[&input])?;
                say!(
                    "wrote {} ({} bytes: {} with its {} targets decoded)",
                    output.display(),
                    out.len(),
                    input.display(),
                    fxz::io::gltf::FXZ_EXTENSION
                );
                return Ok(ExitCode::SUCCESS);
            }
            // A cache's size follows from the header's counts: refuse before opening (the
            // glb's is checked on the open decoder; no second parse for it).
            let predicted = match ext.as_str() {
                "pc2" | "mdd" => {
                    let info = fxz::decode::read_info(&bytes, &fxz::Limits::default())
                        .map_err(|e| in_file(&input, e))?;
                    let (v, f) = (info.vertex_count, info.frame_count);
                    let size = if ext == "pc2" {
                        fxz::io::pc2::pc2_size(v, f)
                    } else {
                        fxz::io::pc2::mdd_size(v, f)
                    };
                    Some((size, v, f))
                }
                _ => None,
            };
            if let Some((p, v, f)) = predicted.filter(|&(p, _, _)| p > max_output) {
                return Err(Error::InvalidArgument(format!(
                    "{}: {v} vertices × {f} frames make a {p}-byte {ext}, more than --max-output {max_output}",
                    input.display()
                )));
            }
            let pb = spinner("opening (rebuilding the basis if implicit)");
            let dec = Decoder::new(&bytes).map_err(|e| in_file(&input, e))?;
            pb.set_message("writing");
            let out = match (ext.as_str(), &template) {
                ("glb", Some(t)) => {
                    let out = templated_glb(&dec, t, mesh)?;
                    pb.finish_and_clear();
                    write_atomic(&output, &out, &[&input, t])?;
                    say!(
                        "wrote {} ({} bytes: {} with {} decoded targets)",
                        output.display(),
                        out.len(),
                        t.display(),
                        dec.target_count()
                    );
                    return Ok(ExitCode::SUCCESS);
                }
                (_, Some(_)) => {
                    return Err(Error::InvalidArgument(
                        "--template needs a .glb output".into(),
                    ));
                }
                ("glb", None) => {
                    let p = decoded_glb_size(&dec)?;
                    if p > max_output {
                        return Err(Error::InvalidArgument(format!(
                            "{}: the decoded glb would be about {p} bytes, more than --max-output {max_output} (a .pc2 holds frames more compactly)",
                            input.display()
                        )));
                    }
                    decoded_glb(&dec)?
                }
                ("pc2" | "mdd", None) => {
                    // Streamed: one frame in memory at a time, however long the cache.
                    let (v, f) = (dec.vertex_count(), dec.frame_count());
                    write_atomic_with(&output, &[&input], |w| {
                        let mut w = w;
                        if ext == "pc2" {
                            fxz::io::pc2::write_to(&mut w, v, f, dec.frames())
                        } else {
                            let fps = if f > 1 {
                                1.0 / (dec.time(1) - dec.time(0)) as f32
                            } else {
                                30.0
                            };
                            fxz::io::pc2::write_mdd_to(&mut w, v, f, fps, dec.frames())
                        }
                    })?;
                    pb.finish_and_clear();
                    say!(
                        "wrote {} ({} bytes, {f} frames)",
                        output.display(),
                        predicted.map_or(0, |p| p.0)
                    );
                    return Ok(ExitCode::SUCCESS);
                }
                _ => {
                    return Err(Error::InvalidArgument(format!(
                        "{}: output must be .glb, .pc2 or .mdd",
                        output.display()
                    )));
                }
            };
            pb.finish_and_clear();
            write_atomic(&output, &out, &[&input])?;
            say!(
                "wrote {} ({} bytes, {} frames)",
                output.display(),
                out.len(),
                dec.frame_count()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Info { input, json } => {
            let bytes = read_file(&input)?;
            let info = fxz::decode::read_info(&bytes, &fxz::Limits::default())
                .map_err(|e| in_file(&input, e))?;
            if json || reporting() {
                let o = serde_json::json!({
                    "version": format!("{}.{}", info.version.major, info.version.minor),
                    "mode": format!("{:?}", info.mode).to_lowercase(), "basis": format!("{:?}", info.basis_kind).to_lowercase(),
                    "vertices": info.vertex_count, "welded": info.welded_count, "triangles": info.triangle_count,
                    "control_points": info.control_points, "fixed": info.fixed_count, "targets": info.target_count,
                    "frames": info.frame_count, "residual": info.has_residual, "ks": info.ks, "kb": info.kb,
                    "mass": if info.mass == 0 { "voronoi" } else { "barycentric" }, "duration": info.duration,
                    "diagonal": info.diagonal, "file_bytes": info.file_bytes, "names": info.names,
                    "sections": info.sections.iter().map(|s| serde_json::json!({"tag": s.tag, "required": s.required, "stored": s.stored_len, "raw": s.raw_len})).collect::<Vec<_>>(),
                    "meta": info.meta.as_deref().and_then(|m| serde_json::from_str::<serde_json::Value>(m).ok()),
                    "clips": info.clips.iter().map(|c| serde_json::json!({"name": c.name, "first_key": c.first_key, "keys": c.key_count, "start": c.start, "end": c.end})).collect::<Vec<_>>(),
                });
                emit_json("info", o, json)?;
            }
            if !json {
                say!(
                    "{}: fxz {}.{}, {} bytes",
                    input.display(),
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
                    "{} frames over {:.3} s, {} targets; ks {}, kb {}, mass {}",
                    info.frame_count,
                    info.duration,
                    info.target_count,
                    info.ks,
                    info.kb,
                    if info.mass == 0 {
                        "voronoi"
                    } else {
                        "barycentric"
                    }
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
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Verify {
            input,
            against,
            rest,
            max_error,
            json,
        } => {
            let bytes = read_file(&input)?;
            let dec = Decoder::new(&bytes).map_err(|e| in_file(&input, e))?;
            let anim = fxz::io::read(&against, rest.as_deref())?;
            let diag = anim.diagonal();
            let err = fxz::encode::measure_decoded(&anim, &dec, diag)?;
            let between = fxz::encode::measure_between_keys(&anim, &dec, diag)?;
            let limit = max_error
                .as_deref()
                .map(|s| parse_error(s, diag))
                .transpose()?;
            let worst = between.map_or(err.max, |b| err.max.max(b.max));
            if json || reporting() {
                let o = serde_json::json!({"error": error_json(&err), "between_keys": between.as_ref().map(error_json), "max_error_requested": limit, "ok": limit.is_none_or(|l| worst <= l)});
                emit_json("verify", o, json)?;
            }
            if !json {
                print_error(&err);
                if let Some(b) = &between {
                    say!(
                        "between keys (halfway, played with the track's interpolation): max {:.4e} ({:.4} %)",
                        b.max,
                        100.0 * b.max / diag
                    );
                }
            }
            if let Some(l) = limit {
                if !(worst <= l) {
                    eprintln!("fxz: error: max error {worst:.4e} exceeds {l:.4e}");
                    return Ok(ExitCode::from(3));
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Compare {
            reference,
            candidate,
            radius,
            json,
        } => {
            let a = fxz::io::read(&reference, None)?;
            let b = fxz::io::read(&candidate, None)?;
            let diag = a.diagonal();
            let radius = parse_error(&radius, diag)?;
            let pb = spinner("matching vertices");
            let corr = fxz::compare::correspond(&a, &b, radius)?;
            pb.set_message("measuring");
            let err = fxz::compare::compare(&a, &b, &corr)?;
            pb.finish_and_clear();
            let size = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
            let (sa, sb) = (size(&reference), size(&candidate));
            if json || reporting() {
                emit_json(
                    "compare",
                    serde_json::json!({
                        "reference": reference.display().to_string(),
                        "candidate": candidate.display().to_string(),
                        "reference_bytes": sa, "candidate_bytes": sb,
                        "reference_vertices": a.vertex_count(), "candidate_vertices": b.vertex_count(),
                        "unmatched_within_radius": corr.far, "max_rest_distance": corr.max_rest_distance,
                        "error": error_json(&err),
                    }),
                    json,
                )?;
            }
            if !json {
                say!(
                    "{} vertices matched to {} candidate vertices ({} beyond the radius; largest rest distance {:.3e})",
                    a.vertex_count(),
                    b.vertex_count(),
                    corr.far,
                    corr.max_rest_distance
                );
                say!(
                    "size: {sb} bytes vs {sa} (reference / candidate = {:.2})",
                    sa as f64 / sb.max(1) as f64
                );
                print_error(&err);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Analyze {
            input,
            control_points,
            energy: en,
            area_weighted,
            json,
        } => {
            let anim = input.read()?;
            let opts = AnalyzeOptions {
                counts: control_points,
                energy: energy(&en)?,
                area_weighted,
                ..Default::default()
            };
            let pb = spinner("analysing");
            let a = analyze(&anim, &opts, |s| pb.set_message(s.to_string()))?;
            pb.finish_and_clear();
            for w in a.warnings.iter().take(10) {
                eprintln!("fxz: warning: {w}");
            }
            if a.warnings.len() > 10 {
                eprintln!("fxz: ... and {} more warnings", a.warnings.len() - 10);
            }
            if json || reporting() {
                let mut rows = Vec::new();
                for r in &a.rows {
                    let o = serde_json::json!({
                        "input": input.input.display().to_string(),
                        "vertices": a.vertices, "welded_vertices": a.welded_vertices, "fixed": a.fixed,
                        "frames": a.frames, "columns": a.columns, "mode": format!("{:?}", a.mode).to_lowercase(),
                        "diagonal": a.diagonal, "control_points": r.control_points,
                        "kg_percent": r.error.kg_percent, "rms": r.error.rms, "max": r.error.max, "p99": r.error.p99,
                        "rms_rel": r.error.rms_rel(), "max_rel": r.error.max_rel(), "p99_rel": r.error.p99_rel(),
                        "greedy_rounds": r.rounds,
                        "seconds": {"weld": a.weld_seconds, "operator": a.operator_seconds, "select": r.select_seconds,
                                    "basis": r.basis_seconds, "fit": r.fit_seconds, "measure": r.measure_seconds}
                    });
                    rows.push(o);
                }
                emit_json("analyze", serde_json::json!({"rows": rows}), json)?;
            }
            if !json {
                say!(
                    "{}: {} vertices ({} welded, {} fixed), {} frames, {} {} fitted, diagonal {:.4}",
                    input.input.display(),
                    a.vertices,
                    a.welded_vertices,
                    a.fixed,
                    a.frames,
                    a.columns,
                    if a.mode == Mode::Frames {
                        "frames"
                    } else {
                        "targets"
                    },
                    a.diagonal
                );
                say!(
                    "weld {:.3}s, operator+symbolic {:.3}s",
                    a.weld_seconds,
                    a.operator_seconds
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
                for r in &a.rows {
                    say!(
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
            Ok(ExitCode::SUCCESS)
        }
        Command::Blend {
            input,
            weights,
            importance,
            output,
        } => {
            let bytes = read_file(&input)?;
            let dec = Decoder::new(&bytes).map_err(|e| in_file(&input, e))?;
            let names = &dec.info().names;
            let mut w = vec![0.0f64; dec.target_count()];
            for pair in weights.split(',').filter(|p| !p.trim().is_empty()) {
                let (name, value) = pair.split_once('=').ok_or_else(|| {
                    Error::InvalidArgument(format!("--weights: '{pair}' is not NAME=WEIGHT"))
                })?;
                let j = names
                    .iter()
                    .position(|n| n == name.trim())
                    .or_else(|| name.trim().parse::<usize>().ok().filter(|&j| j < w.len()))
                    .ok_or_else(|| {
                        Error::InvalidArgument(format!(
                            "--weights: no target '{}' (targets: {})",
                            name.trim(),
                            names.join(", ")
                        ))
                    })?;
                w[j] = value.trim().parse().map_err(|_| {
                    Error::InvalidArgument(format!("--weights: '{value}' is not a number"))
                })?;
            }
            let imp = match &importance {
                Some(p) => {
                    let text = std::fs::read_to_string(p).map_err(|e| Error::Input {
                        path: p.display().to_string(),
                        message: e.to_string(),
                    })?;
                    let v: Vec<f64> = serde_json::from_str(&text).map_err(|e| Error::Input {
                        path: p.display().to_string(),
                        message: format!("expected a JSON array of numbers: {e}"),
                    })?;
                    Some(v)
                }
                None => None,
            };
            let pos = fxz::blend::blend_parameters(&dec, &w, imp.as_deref())?;
            if has_ext(&output, "fxz") {
                let model = fxz::blend::blend_model(&dec, &w, imp.as_deref(), "blend")?;
                let out = fxz::container::write(&model.to_sections())?;
                // Measured on the bytes as written, so the figure printed is the truth.
                let back = Decoder::new(&out)?;
                let mut got = vec![0.0f32; back.vertex_count() * 3];
                back.target_shape(0, &mut got)?;
                let worst = got
                    .iter()
                    .zip(&pos)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0f32, f32::max);
                write_atomic(&output, &out, &[&input])?;
                say!(
                    "wrote {} ({} bytes; max deviation from the exact blend {:.3e}, {:.5}% of the diagonal)",
                    output.display(),
                    out.len(),
                    worst,
                    100.0 * worst as f64 / dec.model().diagonal.max(f64::MIN_POSITIVE)
                );
                return Ok(ExitCode::SUCCESS);
            }
            let welded: Vec<[f32; 3]> = dec.model().map.iter().enumerate().fold(
                vec![[0.0f32; 3]; dec.info().welded_count],
                |mut acc, (o, &wi)| {
                    acc[wi as usize] = [pos[3 * o], pos[3 * o + 1], pos[3 * o + 2]];
                    acc
                },
            );
            let glb = fxz::io::glb::static_mesh(&welded, &dec.model().triangles)?;
            write_atomic(&output, &glb, &[&input])?;
            say!("wrote {} ({} bytes)", output.display(), glb.len());
            Ok(ExitCode::SUCCESS)
        }
        Command::Muscle {
            rig,
            mesh,
            landmarks,
            expression,
            contract,
            energy: en,
            output,
        } => {
            let (rest, tris) = read_mesh(&mesh)?;
            let surface = fxz::mesh::Surface::weld(&rest, &tris, &[], Default::default())?;
            let lm = Landmarks::read(&landmarks)?;
            let map = |v: u32, what: &str| -> Result<u32, Error> {
                surface
                    .file_to_welded
                    .get(v as usize)
                    .copied()
                    .ok_or_else(|| Error::Input {
                        path: landmarks.display().to_string(),
                        message: format!("{what} {v} is out of range ({} vertices)", rest.len()),
                    })
            };
            let handles: Vec<u32> = lm
                .control_points
                .iter()
                .map(|&v| map(v, "control point"))
                .collect::<Result<_, _>>()?;
            let diag = fxz::mesh::bbox_diagonal(&rest);
            let fapu = match lm.fapu(&rest)? {
                Some(f) => f,
                None => {
                    eprintln!(
                        "fxz: note: no \"es\" pair or named eye corners in {}; FAPU = diagonal / 10",
                        landmarks.display()
                    );
                    diag / 10.0
                }
            };
            let mut fixed = match (lm.json["nose_tip"].as_u64(), lm.json["forehead"].as_u64()) {
                (Some(n), Some(f)) => {
                    let mut fx = fxz::solve::select::fixed_paper(
                        &surface,
                        map(n as u32, "nose_tip")?,
                        map(f as u32, "forehead")?,
                    )?;
                    fx.retain(|v| !handles.contains(v));
                    fx
                }
                _ => Vec::new(),
            };
            fixed.extend(fxz::solve::select::unconstrained_components(
                &surface, &handles,
            ));
            fixed.sort_unstable();
            fixed.dedup();
            let rig_json = if rig == "builtin:six" {
                serde_json::from_str(fxz::muscle::PRESET_SIX)
                    .map_err(|e| Error::InvalidArgument(format!("built-in rig: {e}")))?
            } else {
                read_json(Path::new(&rig))?
            };
            let rig_name = rig;
            let frame = fxz::muscle::RigFrame {
                positions: &rest,
                names: &lm.names,
                fapu,
            };
            let rig = fxz::muscle::parse_rig(&rig_json, &frame).map_err(|e| Error::Input {
                path: rig_name.clone(),
                message: e.to_string(),
            })?;
            let exprs: Vec<String> = match expression.as_deref() {
                Some("all") => rig.expressions.iter().map(|(n, _)| n.clone()).collect(),
                Some(e) => vec![e.to_string()],
                None => Vec::new(),
            };
            if exprs.is_empty() && contract.trim().is_empty() {
                return Err(Error::InvalidArgument(
                    "give --expression NAME (or all) or --contract NAME=W".into(),
                ));
            }
            let mut sets = Vec::new();
            for e in exprs
                .iter()
                .map(Some)
                .chain(exprs.is_empty().then_some(None))
            {
                let mut w = match e {
                    Some(e) => rig.expression(e)?,
                    None => vec![0.0f64; rig.muscles.len()],
                };
                for pair in contract.split(',').filter(|p| !p.trim().is_empty()) {
                    let (name, value) = pair.split_once('=').ok_or_else(|| {
                        Error::InvalidArgument(format!("--contract: '{pair}' is not NAME=W"))
                    })?;
                    let v: f64 = value.trim().parse().map_err(|_| {
                        Error::InvalidArgument(format!("--contract: '{value}' is not a number"))
                    })?;
                    rig.set(&mut w, name.trim(), v)?;
                }
                sets.push((e.cloned().unwrap_or_else(|| "contraction".into()), w));
            }
            let cps: Vec<[f64; 3]> = handles
                .iter()
                .map(|&h| surface.positions[h as usize])
                .collect();
            let basis = fxz::solve::build_basis(
                &surface,
                energy(&en)?,
                &fxz::solve::Constraints { handles, fixed },
            )?;
            let n = surface.vertex_count();
            let mut deltas = Vec::with_capacity(sets.len());
            let mut still = std::collections::BTreeSet::new();
            for (_, w) in &sets {
                let (dp, unregistered) = fxz::muscle::displacements(&rig.muscles, w, &cps, fapu)?;
                still.extend(unregistered);
                let mut d = vec![0.0f64; n * 3];
                basis.apply_add(&dp, &mut d);
                deltas.push(
                    d.chunks_exact(3)
                        .map(|x| [x[0] as f32, x[1] as f32, x[2] as f32])
                        .collect::<Vec<_>>(),
                );
            }
            if !still.is_empty() {
                eprintln!(
                    "fxz: note: {} of {} control points are registered with no muscle and stay still",
                    still.len(),
                    cps.len()
                );
            }
            let to32 = |p: &[f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
            let glb = if sets.len() == 1 {
                let pos: Vec<[f32; 3]> = surface
                    .positions
                    .iter()
                    .zip(&deltas[0])
                    .map(|(p, d)| [0, 1, 2].map(|a| p[a] as f32 + d[a]))
                    .collect();
                fxz::io::glb::static_mesh(&pos, &surface.triangles)?
            } else {
                // Each expression rises and falls in its own second.
                let k = sets.len();
                let times: Vec<f32> = (0..=2 * k).map(|t| t as f32 * 0.5).collect();
                let weights: Vec<Vec<f32>> = (0..=2 * k)
                    .map(|t| {
                        (0..k)
                            .map(|j| if t == 2 * j + 1 { 1.0 } else { 0.0 })
                            .collect()
                    })
                    .collect();
                let names: Vec<String> = sets.iter().map(|(n, _)| n.clone()).collect();
                let pos: Vec<[f32; 3]> = surface.positions.iter().map(to32).collect();
                fxz::io::glb::write(&fxz::io::glb::GlbAnimation {
                    positions: &pos,
                    triangles: &surface.triangles,
                    names: &names,
                    targets: &deltas,
                    times: &times,
                    weights: &weights,
                    one_hot: false,
                    clips: &[],
                    interpolation: "LINEAR",
                    normals: true,
                    normal_of: &[],
                })?
            };
            write_atomic(&output, &glb, &[&mesh, Path::new(&rig_name), &landmarks])?;
            say!(
                "wrote {} ({} bytes; {} expression(s); FAPU {fapu:.4})",
                output.display(),
                glb.len(),
                sets.len()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Clone {
            input,
            target,
            landmarks,
            target_landmarks,
            energy: en,
            output,
        } => {
            let bytes = read_file(&input)?;
            let dec = Decoder::new(&bytes).map_err(|e| in_file(&input, e))?;
            let (trest, ttris) = read_mesh(&target)?;
            let tsurf = fxz::mesh::Surface::weld(&trest, &ttris, &[], Default::default())?;
            let src_lm = Landmarks::read(&landmarks)?;
            let tgt_lm = Landmarks::read(&target_landmarks)?;
            let map = &dec.model().map;
            let to_welded = |v: u32, path: &Path, table: &[u32]| -> Result<u32, Error> {
                table.get(v as usize).copied().ok_or_else(|| Error::Input {
                    path: path.display().to_string(),
                    message: format!("vertex {v} is out of range ({} vertices)", table.len()),
                })
            };
            let src_cp: Vec<u32> = src_lm
                .control_points
                .iter()
                .map(|&v| to_welded(v, &landmarks, map))
                .collect::<Result<_, _>>()?;
            let tgt_cp: Vec<u32> = tgt_lm
                .control_points
                .iter()
                .map(|&v| to_welded(v, &target_landmarks, &tsurf.file_to_welded))
                .collect::<Result<_, _>>()?;
            let src_surf = dec.surface()?;
            let src_pos = &src_surf.positions;
            let fapu = |lm: &Landmarks, pos: &[[f64; 3]]| -> Result<f64, Error> {
                lm.fapu(pos)?.ok_or_else(|| Error::Input {
                    path: lm.path.display().to_string(),
                    message: "cloning needs a FAPU: an \"es\" pair (inner eye corners) or named landmarks".into(),
                })
            };
            let src_file_pos: Vec<[f64; 3]> = map.iter().map(|&w| src_pos[w as usize]).collect();
            let src = fxz::clone::Face {
                surface: &src_surf,
                control_points: &src_cp,
                fapu: fapu(&src_lm, &src_file_pos)?,
            };
            let tgt = fxz::clone::Face {
                surface: &tsurf,
                control_points: &tgt_cp,
                fapu: fapu(&tgt_lm, &trest)?,
            };
            let anim = fxz::clone::clone_expressions(&dec, &src, &tgt, energy(&en)?, &[])?;
            let opts = EncodeOptions {
                handles: Some(
                    tgt_cp
                        .iter()
                        .map(|&w| tsurf.welded_to_file[w as usize])
                        .collect(),
                ),
                fixed: FixedChoice::None,
                energy: energy(&en)?,
                max_error: Some(1e-4 * anim.diagonal()),
                ..Default::default()
            };
            let (out, report) = encode(&anim, &opts, |_| {})?;
            write_atomic(&output, &out, &[&input, &target])?;
            say!(
                "wrote {} ({} bytes, {} targets on {} vertices; FAPU ratio {:.4})",
                output.display(),
                out.len(),
                report.targets,
                report.vertices,
                tgt.fapu / src.fapu
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Render {
            input,
            frame,
            time,
            heatmap,
            against,
            scale,
            width,
            output,
        } => {
            if !(16..=8192).contains(&width) {
                return Err(Error::InvalidArgument(
                    "--width must be in 16..=8192".into(),
                ));
            }
            let bytes = read_file(&input)?;
            let dec = Decoder::new(&bytes).map_err(|e| in_file(&input, e))?;
            let mut pos = vec![0.0f32; dec.vertex_count() * 3];
            let f = frame.unwrap_or(0);
            match time {
                Some(t) => dec.sample(t, &mut pos)?,
                None => dec.decode_frame(f, &mut pos)?,
            }
            // Render the welded surface (the file's triangles are over welded vertices).
            let welded = dec.info().welded_count;
            let mut wpos = vec![0.0f64; welded * 3];
            let mut first = vec![usize::MAX; welded];
            for (o, &w) in dec.model().map.iter().enumerate() {
                if first[w as usize] == usize::MAX {
                    first[w as usize] = o;
                    for a in 0..3 {
                        wpos[3 * w as usize + a] = pos[3 * o + a] as f64;
                    }
                }
            }
            let values = if heatmap {
                let orig = against.as_ref().ok_or_else(|| {
                    Error::InvalidArgument("--heatmap needs --against ORIG".into())
                })?;
                let anim = fxz::io::read(orig, None)?;
                if anim.vertex_count() != dec.vertex_count() || f >= anim.frame_count().max(1) {
                    return Err(Error::InvalidArgument(format!(
                        "{} does not match {} (vertex or frame count)",
                        orig.display(),
                        input.display()
                    )));
                }
                let want = if anim.frame_count() > 0 {
                    anim.frame_positions(f)
                } else {
                    anim.rest.iter().flatten().copied().collect()
                };
                let err: Vec<f64> = first
                    .iter()
                    .map(|&o| {
                        ((0..3)
                            .map(|a| (want[3 * o + a] - pos[3 * o + a] as f64).powi(2))
                            .sum::<f64>())
                        .sqrt()
                    })
                    .collect();
                let s = match &scale {
                    Some(s) => parse_error(s, anim.diagonal())?,
                    None => err.iter().copied().fold(0.0, f64::max),
                };
                Some((err, s))
            } else {
                None
            };
            let rest = dec.welded_rest().to_vec();
            let img = fxz::render::render(
                &wpos,
                &dec.model().triangles,
                &rest,
                width,
                values.as_ref().map(|(v, s)| (&v[..], *s)),
            )?;
            let mut png_bytes = Vec::new();
            {
                let mut enc =
                    png::Encoder::new(&mut png_bytes, img.width as u32, img.height as u32);
                enc.set_color(png::ColorType::Rgb);
                enc.set_depth(png::BitDepth::Eight);
                let mut w = enc
                    .write_header()
                    .map_err(|e| Error::InvalidArgument(format!("png: {e}")))?;
                w.write_image_data(&img.rgb)
                    .map_err(|e| Error::InvalidArgument(format!("png: {e}")))?;
            }
            write_atomic(&output, &png_bytes, &[&input])?;
            match values {
                Some((_, s)) => say!(
                    "wrote {} ({}×{}; red = error {s:.4e})",
                    output.display(),
                    img.width,
                    img.height
                ),
                None => say!("wrote {} ({}×{})", output.display(), img.width, img.height),
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Synth { landmarks, output } => {
            let a = fxz::synth::face();
            let bytes = fxz::io::glb::from_animation(&a)?;
            write_atomic(&output, &bytes, &[])?;
            if let Some(l) = landmarks {
                write_atomic(&l, fxz::synth::face_landmarks_json().as_bytes(), &[])?;
                say!("wrote {}", l.display());
            }
            say!(
                "wrote {} ({} bytes, {} vertices, {} frames)",
                output.display(),
                bytes.len(),
                a.vertex_count(),
                a.frame_count()
            );
            Ok(ExitCode::SUCCESS)
        }
    }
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

/// The template glb with the decoded targets: checks that the template is the encoded
/// asset (same vertex count, rest positions within 1 % of the diagonal).
fn templated_glb(dec: &Decoder, t: &Path, mesh: Option<String>) -> Result<Vec<u8>, Error> {
    let name = t.display().to_string();
    if dec.info().mode != Mode::Expressions {
        return Err(Error::InvalidArgument(
            "--template needs an expressions-mode .fxz (morph targets)".into(),
        ));
    }
    let opts = fxz::io::gltf::Options {
        mesh,
        ..Default::default()
    };
    let orig = fxz::io::gltf::read(t, &opts)?;
    let n = dec.vertex_count();
    if orig.vertex_count() != n {
        return Err(Error::Input {
            path: name,
            message: format!(
                "the template mesh has {} vertices, the .fxz {n}: not the encoded asset (or give --mesh)",
                orig.vertex_count()
            ),
        });
    }
    let rest = file_order(dec, dec.welded_rest());
    let tol = 1e-2 * dec.model().diagonal.max(f64::MIN_POSITIVE);
    if let Some((v, d)) = rest
        .iter()
        .zip(&orig.rest)
        .map(|(a, b)| {
            (0..3)
                .map(|k| (f64::from(a[k]) - b[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .enumerate()
        .find(|&(_, d)| d > tol)
    {
        return Err(Error::Input {
            path: name,
            message: format!(
                "vertex {v} of the template is {d:.4e} away from the .fxz's: not the encoded asset"
            ),
        });
    }
    let deltas: Vec<Vec<[f32; 3]>> = (0..dec.target_count())
        .map(|j| file_order(dec, dec.welded_target(j).unwrap_or(&[])))
        .collect();
    let bytes = read_file(t)?;
    fxz::io::gltf::replace_targets(&bytes, &name, &opts, &deltas)
}

/// Welded per-vertex values (welded × 3) in the file's vertex order, through the output map.
fn file_order(dec: &Decoder, welded: &[f64]) -> Vec<[f32; 3]> {
    dec.model()
        .map
        .iter()
        .map(|&w| {
            let w = 3 * w as usize;
            [welded[w] as f32, welded[w + 1] as f32, welded[w + 2] as f32]
        })
        .collect()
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

/// About how many bytes [`decoded_glb`] writes (positions, normals, indices, every target
/// with its normals, times and weights), from counts alone, before building anything.
fn decoded_glb_size(dec: &Decoder) -> Result<u64, Error> {
    let (v, t, f) = (
        dec.vertex_count() as u64,
        dec.info().triangle_count as u64,
        dec.frame_count() as u64,
    );
    let m = dec.info().control_points as u64;
    let (k, weights) = if dec.info().mode == Mode::Expressions {
        let k = dec.target_count() as u64;
        (k, 4 * f * k)
    } else if dec.model().residual.is_none() && 3 * m < f {
        (3 * m, 4 * f * 3 * m)
    } else {
        (f, 8 * f)
    };
    Ok(24 * v + 12 * t + 24 * v * k + 4 * f + weights + 4096)
}

fn decoded_glb(dec: &Decoder) -> Result<Vec<u8>, Error> {
    // The file's own vertices, in its order (a drop-in for the original's indices): welded
    // values scattered through the output map, triangles on each welded vertex's first file
    // vertex, and the other copies (seams) borrowing that vertex's normal.
    let first = dec.welded_representatives();
    let map = &dec.model().map;
    let normal_of: Vec<u32> = map.iter().map(|&w| first[w as usize]).collect();
    let scatter = |v: &[f64]| file_order(dec, v);
    let rest = scatter(dec.welded_rest());
    let tris = dec.output_triangles();
    let fc = dec.frame_count();
    let times: Vec<f32> = (0..fc).map(|f| dec.time(f) as f32).collect();
    let interp = match dec.info().interpolation {
        fxz::model::Interpolation::Step => "STEP",
        fxz::model::Interpolation::Linear => "LINEAR",
    };
    let (names, targets, weights, interp) = if dec.info().mode == Mode::Expressions {
        let targets: Vec<Vec<[f32; 3]>> = (0..dec.target_count())
            .map(|j| scatter(dec.welded_target(j).unwrap_or(&[])))
            .collect();
        (dec.target_names(), targets, dec.weight_track().1, interp)
    } else if dec.model().residual.is_none() && 3 * dec.info().control_points < fc {
        // The paper's own representation: 3·m targets (column c of B along axis a) whose
        // weights are the parameter tracks P_f. Exact, since positions are linear in P, and
        // smaller than one target per frame when 3·m < frames.
        let basis = dec.basis()?;
        let m = basis.cols();
        let mut targets = Vec::with_capacity(3 * m);
        let mut names = Vec::with_capacity(3 * m);
        for c in 0..m {
            for a in 0..3 {
                targets.push(
                    map.iter()
                        .map(|&w| {
                            let mut v = [0.0f32; 3];
                            v[a] = basis.get(w as usize, c) as f32;
                            v
                        })
                        .collect::<Vec<_>>(),
                );
                names.push(format!("cp{c}_{}", ["x", "y", "z"][a]));
            }
        }
        let step = dec.model().params.step;
        let weights: Vec<Vec<f32>> = dec
            .model()
            .params
            .q
            .chunks_exact(3 * m)
            .map(|p| p.iter().map(|&q| (q as f64 * step) as f32).collect())
            .collect();
        (names, targets, weights, interp)
    } else {
        // One target per frame, one-hot weights: exact for any residual.
        let targets: Vec<Vec<[f32; 3]>> = (0..fc).map(|f| scatter(&dec.welded_frame(f))).collect();
        let names: Vec<String> = (0..fc).map(|f| format!("frame_{f}")).collect();
        // One-hot weights, which the glb writer stores sparsely (F values, not F²).
        (names, targets, Vec::new(), "STEP")
    };
    let one_hot = weights.is_empty();
    let clips: Vec<(String, usize)> = dec
        .clips()
        .iter()
        .map(|c| (c.name.clone(), c.first_key))
        .collect();
    fxz::io::glb::write(&fxz::io::glb::GlbAnimation {
        clips: &clips,
        positions: &rest,
        triangles: &tris,
        names: &names,
        targets: &targets,
        times: &times,
        weights: &weights,
        one_hot,
        interpolation: interp,
        normals: true,
        normal_of: &normal_of,
    })
}

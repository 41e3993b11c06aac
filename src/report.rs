//! The JSON reports of the command-line tool (`--json`, `--report FILE`): one serde type per
//! command, built from the library's own results, every one wrapped with the schema version,
//! the generator and the command. The layout is versioned by [`SCHEMA`]: a field that changes
//! meaning or goes bumps it; new fields do not.

use crate::analysis::Analysis;
use crate::compare::Correspondence;
use crate::decode::Info;
use crate::encode::EncodeReport;
use crate::fit::metrics::ErrorReport;
use crate::format::container::SectionInfo;
use serde::Serialize;

/// The version of the reports' layout.
pub const SCHEMA: &str = "fxz-report/1";

/// What wrote the report.
pub const GENERATOR: &str = concat!("fxz ", env!("CARGO_PKG_VERSION"));

/// A report as written: the command's fields plus `schema`, `generator` and `command`.
#[derive(Serialize)]
pub struct Report<'a, T: Serialize> {
    /// [`SCHEMA`].
    pub schema: &'static str,
    /// [`GENERATOR`].
    pub generator: &'static str,
    /// The subcommand (`encode`, `info`, …).
    pub command: &'a str,
    /// The command's own fields, at the top level.
    #[serde(flatten)]
    pub body: T,
}

/// One line of JSON for `body` as the report of `command`.
pub fn to_json<T: Serialize>(command: &str, body: T) -> String {
    let r = Report {
        schema: SCHEMA,
        generator: GENERATOR,
        command,
        body,
    };
    // Serialising plain structs of numbers and strings cannot fail.
    serde_json::to_string(&r).unwrap_or_default()
}

fn lower(x: impl std::fmt::Debug) -> String {
    format!("{x:?}").to_lowercase()
}

/// Error statistics (absolute, and relative to the diagonal).
#[derive(Serialize)]
pub struct ErrorJson {
    /// Root mean square vertex error.
    pub rms: f64,
    /// Largest vertex error.
    pub max: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Karni–Gotsman error, percent.
    pub kg_percent: f64,
    /// `rms / diagonal`.
    pub rms_rel: f64,
    /// `max / diagonal`.
    pub max_rel: f64,
    /// `p99 / diagonal`.
    pub p99_rel: f64,
    /// The bounding-box diagonal the relative figures divide by.
    pub diagonal: f64,
}

impl From<&ErrorReport> for ErrorJson {
    fn from(e: &ErrorReport) -> Self {
        ErrorJson {
            rms: e.rms,
            max: e.max,
            p99: e.p99,
            kg_percent: e.kg_percent,
            rms_rel: e.rms_rel(),
            max_rel: e.max_rel(),
            p99_rel: e.p99_rel(),
            diagonal: e.diagonal,
        }
    }
}

/// One section of a file: its tag and sizes.
#[derive(Serialize)]
pub struct SectionJson {
    /// Four-letter tag.
    pub tag: String,
    /// Whether a reader must understand it (absent from encode reports, which write only
    /// sections of their own).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub required: Option<bool>,
    /// Bytes stored.
    pub stored: u64,
    /// Bytes after decompression.
    pub raw: u64,
}

fn sections(s: &[SectionInfo], with_required: bool) -> Vec<SectionJson> {
    s.iter()
        .map(|s| SectionJson {
            tag: s.tag.clone(),
            required: with_required.then_some(s.required),
            stored: s.stored_len,
            raw: s.raw_len,
        })
        .collect()
}

/// One control-point count the encoder tried.
#[derive(Serialize)]
pub struct TrialJson {
    /// m.
    pub control_points: usize,
    /// File bytes at that m (`null`: stopped before a measurement, its file already no
    /// smaller than the best one).
    pub bytes: Option<usize>,
    /// Max error at that m (`null` as for `bytes`).
    pub max_error: Option<f64>,
}

/// `fxz encode` (one file).
#[derive(Serialize)]
pub struct EncodeJson {
    /// The output path.
    pub output: String,
    /// Output vertices.
    pub vertices: usize,
    /// Welded vertices.
    pub welded: usize,
    /// Fixed vertices.
    pub fixed: usize,
    /// Control points (m).
    pub control_points: usize,
    /// Frames.
    pub frames: usize,
    /// Morph targets.
    pub targets: usize,
    /// `frames` or `expressions`.
    pub mode: String,
    /// `implicit` or `stored`.
    pub basis: String,
    /// Measured on the decoded file.
    pub error: ErrorJson,
    /// The bound asked for (absolute), if any.
    pub max_error_requested: Option<f64>,
    /// Bytes of the `.fxz`.
    pub file_bytes: usize,
    /// Bytes of the input (0 from stdin).
    pub input_bytes: u64,
    /// Bytes of the same animation as a raw float32 cache.
    pub raw_f32_bytes: usize,
    /// Paper eq. 16: `m/n + m/(3E)`.
    pub eq16_ratio: f64,
    /// The file's sections.
    pub sections: Vec<SectionJson>,
    /// Every control-point count tried.
    pub trials: Vec<TrialJson>,
}

impl EncodeJson {
    /// The report of an encode that wrote `output` from `input_bytes` bytes.
    pub fn new(
        r: &EncodeReport,
        output: String,
        input_bytes: u64,
        max_error_requested: Option<f64>,
    ) -> EncodeJson {
        EncodeJson {
            output,
            vertices: r.vertices,
            welded: r.welded,
            fixed: r.fixed,
            control_points: r.control_points,
            frames: r.frames,
            targets: r.targets,
            mode: lower(r.mode),
            basis: lower(r.basis),
            error: (&r.error).into(),
            max_error_requested,
            file_bytes: r.file_bytes,
            input_bytes,
            raw_f32_bytes: r.raw_f32_bytes,
            eq16_ratio: r.eq16_ratio,
            sections: sections(&r.sections, false),
            trials: r
                .trials
                .iter()
                .map(|t| TrialJson {
                    control_points: t.control_points,
                    bytes: t.bytes,
                    max_error: t.max_error,
                })
                .collect(),
        }
    }
}

/// One file of `fxz encode … --out-dir` (successful rows carry sizes, failed ones the error).
#[derive(Serialize, Default)]
pub struct BatchFileJson {
    /// The input path.
    pub input: String,
    /// Whether it was encoded.
    pub ok: bool,
    /// The output path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub output: Option<String>,
    /// Input bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_bytes: Option<u64>,
    /// `.fxz` bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_bytes: Option<usize>,
    /// Max error, absolute.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_error: Option<f64>,
    /// Max error over the diagonal.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_error_rel: Option<f64>,
    /// Wall-clock seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl BatchFileJson {
    /// A file encoded into `output` in `seconds`.
    pub fn encoded(
        input: String,
        output: String,
        input_bytes: u64,
        r: &EncodeReport,
        seconds: f64,
    ) -> Self {
        BatchFileJson {
            input,
            ok: true,
            output: Some(output),
            input_bytes: Some(input_bytes),
            file_bytes: Some(r.file_bytes),
            max_error: Some(r.error.max),
            max_error_rel: Some(r.error.max_rel()),
            seconds: Some(seconds),
            error: None,
        }
    }

    /// A file that failed with `error`.
    pub fn failed(input: String, error: String) -> Self {
        BatchFileJson {
            input,
            error: Some(error),
            ..Default::default()
        }
    }
}

/// `fxz encode … --out-dir`: every file's row.
#[derive(Serialize)]
pub struct BatchJson {
    /// Rows in input order.
    pub files: Vec<BatchFileJson>,
}

/// A clip of `fxz info`.
#[derive(Serialize)]
pub struct ClipJson {
    /// Name.
    pub name: String,
    /// First key.
    pub first_key: usize,
    /// Keys.
    pub keys: usize,
    /// Start time, seconds.
    pub start: f64,
    /// End time, seconds.
    pub end: f64,
}

/// `fxz info`.
#[derive(Serialize)]
pub struct InfoJson {
    /// `major.minor`.
    pub version: String,
    /// `frames` or `expressions`.
    pub mode: String,
    /// `implicit` or `stored`.
    pub basis: String,
    /// Output vertices.
    pub vertices: usize,
    /// Welded vertices.
    pub welded: usize,
    /// Triangles.
    pub triangles: usize,
    /// Control points.
    pub control_points: usize,
    /// Fixed vertices.
    pub fixed: usize,
    /// Morph targets.
    pub targets: usize,
    /// Frames.
    pub frames: usize,
    /// Whether a residual is stored.
    pub residual: bool,
    /// Stretching weight.
    pub ks: f64,
    /// Bending weight.
    pub kb: f64,
    /// `voronoi` or `barycentric`.
    pub mass: &'static str,
    /// Seconds.
    pub duration: f64,
    /// Bounding-box diagonal.
    pub diagonal: f64,
    /// File bytes.
    pub file_bytes: u64,
    /// Target names.
    pub names: Vec<String>,
    /// Each target's default weight, the pose shown when no animation plays (empty: all 0).
    pub default_weights: Vec<f32>,
    /// Sections.
    pub sections: Vec<SectionJson>,
    /// The META section's JSON, if any and valid.
    pub meta: Option<serde_json::Value>,
    /// Named clips.
    pub clips: Vec<ClipJson>,
}

impl From<&Info> for InfoJson {
    fn from(i: &Info) -> Self {
        InfoJson {
            version: format!("{}.{}", i.version.major, i.version.minor),
            mode: lower(i.mode),
            basis: lower(i.basis_kind),
            vertices: i.vertex_count,
            welded: i.welded_count,
            triangles: i.triangle_count,
            control_points: i.control_points,
            fixed: i.fixed_count,
            targets: i.target_count,
            frames: i.frame_count,
            residual: i.has_residual,
            ks: i.ks,
            kb: i.kb,
            mass: if i.mass == 0 {
                "voronoi"
            } else {
                "barycentric"
            },
            duration: i.duration,
            diagonal: i.diagonal,
            file_bytes: i.file_bytes,
            names: i.names.clone(),
            default_weights: i.default_weights.clone(),
            sections: sections(&i.sections, true),
            meta: i.meta.as_deref().and_then(|m| serde_json::from_str(m).ok()),
            clips: i
                .clips
                .iter()
                .map(|c| ClipJson {
                    name: c.name.clone(),
                    first_key: c.first_key,
                    keys: c.key_count,
                    start: c.start,
                    end: c.end,
                })
                .collect(),
        }
    }
}

/// `fxz verify`.
#[derive(Serialize)]
pub struct VerifyJson {
    /// At the keys.
    pub error: ErrorJson,
    /// Halfway between keys, played with the track's interpolation.
    pub between_keys: Option<ErrorJson>,
    /// The bound asked for (absolute), if any.
    pub max_error_requested: Option<f64>,
    /// Whether the worst error is within the bound.
    pub ok: bool,
    /// Whether the file numbers its vertices its own way (`fxz encode --reorder`), so that
    /// they were matched to the source's by position and motion.
    pub reordered: bool,
}

/// `fxz compare`.
#[derive(Serialize)]
pub struct CompareJson {
    /// The reference path.
    pub reference: String,
    /// The candidate path.
    pub candidate: String,
    /// Reference bytes.
    pub reference_bytes: u64,
    /// Candidate bytes.
    pub candidate_bytes: u64,
    /// Reference vertices.
    pub reference_vertices: usize,
    /// Candidate vertices.
    pub candidate_vertices: usize,
    /// Reference vertices with no candidate vertex within the radius.
    pub unmatched_within_radius: usize,
    /// Largest rest distance of a match.
    pub max_rest_distance: f64,
    /// The error over the matched vertices.
    pub error: ErrorJson,
}

impl CompareJson {
    /// The report of a comparison of files with these sizes and vertex counts.
    pub fn new(
        (reference, reference_bytes, reference_vertices): (String, u64, usize),
        (candidate, candidate_bytes, candidate_vertices): (String, u64, usize),
        corr: &Correspondence,
        error: &ErrorReport,
    ) -> Self {
        CompareJson {
            reference,
            candidate,
            reference_bytes,
            candidate_bytes,
            reference_vertices,
            candidate_vertices,
            unmatched_within_radius: corr.far,
            max_rest_distance: corr.max_rest_distance,
            error: error.into(),
        }
    }
}

/// Stage timings of one analysed control-point count, seconds.
#[derive(Serialize)]
pub struct SecondsJson {
    /// Welding.
    pub weld: f64,
    /// Operators and symbolic factorisation.
    pub operator: f64,
    /// Control-point selection.
    pub select: f64,
    /// Basis.
    pub basis: f64,
    /// Fit.
    pub fit: f64,
    /// Measurement.
    pub measure: f64,
}

/// One row of `fxz analyze`.
#[derive(Serialize)]
pub struct AnalyzeRowJson {
    /// The input path.
    pub input: String,
    /// Output vertices.
    pub vertices: usize,
    /// Welded vertices.
    pub welded_vertices: usize,
    /// Fixed vertices.
    pub fixed: usize,
    /// Frames.
    pub frames: usize,
    /// Columns fitted (frames or targets).
    pub columns: usize,
    /// `frames` or `expressions`.
    pub mode: String,
    /// Bounding-box diagonal.
    pub diagonal: f64,
    /// m.
    pub control_points: usize,
    /// Karni–Gotsman error, percent.
    pub kg_percent: f64,
    /// RMS error.
    pub rms: f64,
    /// Max error.
    pub max: f64,
    /// 99th percentile.
    pub p99: f64,
    /// RMS over the diagonal.
    pub rms_rel: f64,
    /// Max over the diagonal.
    pub max_rel: f64,
    /// p99 over the diagonal.
    pub p99_rel: f64,
    /// Greedy selection rounds.
    pub greedy_rounds: usize,
    /// Stage timings.
    pub seconds: SecondsJson,
}

/// `fxz analyze`.
#[derive(Serialize)]
pub struct AnalyzeJson {
    /// One row per control-point count.
    pub rows: Vec<AnalyzeRowJson>,
}

impl AnalyzeJson {
    /// The report of analysing `input`.
    pub fn new(input: &str, a: &Analysis) -> Self {
        AnalyzeJson {
            rows: a
                .rows
                .iter()
                .map(|r| AnalyzeRowJson {
                    input: input.to_string(),
                    vertices: a.vertices,
                    welded_vertices: a.welded_vertices,
                    fixed: a.fixed,
                    frames: a.frames,
                    columns: a.columns,
                    mode: lower(a.mode),
                    diagonal: a.diagonal,
                    control_points: r.control_points,
                    kg_percent: r.error.kg_percent,
                    rms: r.error.rms,
                    max: r.error.max,
                    p99: r.error.p99,
                    rms_rel: r.error.rms_rel(),
                    max_rel: r.error.max_rel(),
                    p99_rel: r.error.p99_rel(),
                    greedy_rounds: r.rounds,
                    seconds: SecondsJson {
                        weld: a.weld_seconds,
                        operator: a.operator_seconds,
                        select: r.select_seconds,
                        basis: r.basis_seconds,
                        fit: r.fit_seconds,
                        measure: r.measure_seconds,
                    },
                })
                .collect(),
        }
    }
}

/// `fxz encode --order-out`: which source vertex each decoded vertex of a reordered file is
/// ([`crate::encode::EncodeReport::source_vertex`]).
#[derive(Serialize)]
pub struct VertexOrderJson<'a> {
    /// The source vertex of decoded vertex i, at i.
    pub source_vertex: &'a [u32],
}

impl VertexOrderJson<'_> {
    /// The JSON text, `{"source_vertex": [...]}`.
    pub fn to_text(&self) -> String {
        // A slice of integers cannot fail to serialise.
        serde_json::to_string(self).unwrap_or_default()
    }
}

//! `fxz analyze`: how well the paper's representation alone (basis + fitted parameters, no
//! residual) reproduces an animation, for several control-point counts, with stage timings.

use crate::animation::Animation;
use crate::error::Result;
use crate::fit::metrics::{ErrorAccumulator, ErrorReport};
use crate::fit::{Fitter, basis_mat};
use crate::mesh::WeldOptions;
use crate::mesh::operator::Energy;
use crate::prepare::{Mode, frames_from_columns, prepare};
use crate::solve::BasisSolver;
use crate::solve::select::{
    DEFAULT_FIXED_TOLERANCE, SelectOptions, choose_control_points, fixed_static,
};
use std::time::Instant;

/// Settings of [`analyze`].
#[derive(Debug, Clone)]
pub struct AnalyzeOptions {
    /// Control-point counts to try.
    pub counts: Vec<usize>,
    /// Energy parameters.
    pub energy: Energy,
    /// Relative tolerance of the automatic fixed region.
    pub fixed_tolerance: f64,
    /// Area-weighted fit instead of the paper's unweighted one.
    pub area_weighted: bool,
    /// Welding.
    pub weld: WeldOptions,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        AnalyzeOptions {
            counts: vec![16, 47, 128, 256],
            energy: Energy::default(),
            fixed_tolerance: DEFAULT_FIXED_TOLERANCE,
            area_weighted: false,
            // Zero-area triangles are kept: the basis floors them (spec §5 rule 1).
            weld: WeldOptions {
                keep_degenerate: true,
                ..WeldOptions::default()
            },
        }
    }
}

/// The figures for one control-point count.
#[derive(Debug, Clone)]
pub struct AnalyzeRow {
    /// Control points actually used (at least one per moving component).
    pub control_points: usize,
    /// Error over every frame, on the file's vertices.
    pub error: ErrorReport,
    /// Seconds choosing control points (includes their bases).
    pub select_seconds: f64,
    /// Seconds for the final basis solve.
    pub basis_seconds: f64,
    /// Seconds for QR and parameters.
    pub fit_seconds: f64,
    /// Seconds reconstructing and measuring.
    pub measure_seconds: f64,
    /// Greedy rounds.
    pub rounds: usize,
}

/// Whole-run figures.
#[derive(Debug, Clone)]
pub struct Analysis {
    /// File vertices.
    pub vertices: usize,
    /// Welded vertices.
    pub welded_vertices: usize,
    /// Fixed vertices.
    pub fixed: usize,
    /// Frames measured.
    pub frames: usize,
    /// Columns fitted (targets or frames).
    pub columns: usize,
    /// Fit mode.
    pub mode: Mode,
    /// Bounding-box diagonal over the animation.
    pub diagonal: f64,
    /// Seconds welding and gathering.
    pub weld_seconds: f64,
    /// Seconds assembling Q and the symbolic analysis.
    pub operator_seconds: f64,
    /// One row per count.
    pub rows: Vec<AnalyzeRow>,
    /// Geometry warnings, as text.
    pub warnings: Vec<String>,
}

/// Runs the analysis. `progress` receives a line of text per stage.
///
/// # Errors
/// From welding, the solver or the fit.
pub fn analyze(
    anim: &Animation,
    opts: &AnalyzeOptions,
    mut progress: impl FnMut(&str),
) -> Result<Analysis> {
    let t = Instant::now();
    // The same up-front checks as encode: a NaN or infinite input would otherwise hide
    // from every figure analyze reports.
    anim.validate()?;
    let prep = prepare(anim, opts.weld)?;
    let diagonal = anim.diagonal();
    let fixed = fixed_static(&prep.surface, &prep.d, opts.fixed_tolerance);
    let weld_seconds = t.elapsed().as_secs_f64();
    progress(&format!(
        "welded {} → {} vertices, {} fixed",
        anim.vertex_count(),
        prep.surface.vertex_count(),
        fixed.len()
    ));
    let t = Instant::now();
    let solver = BasisSolver::new(&prep.surface, opts.energy)?;
    let operator_seconds = t.elapsed().as_secs_f64();
    let mut rows = Vec::new();
    for &m in &opts.counts {
        progress(&format!("m = {m}: choosing control points"));
        let t = Instant::now();
        let sel = choose_control_points(
            &prep.surface,
            &solver,
            &prep.d,
            fixed.clone(),
            SelectOptions {
                count: m,
                area_weighted: opts.area_weighted,
                ..Default::default()
            },
            |_, _| {},
        )?;
        let select_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let basis = solver.basis(&prep.surface, &sel.constraints)?;
        let basis_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let w = opts.area_weighted.then(|| {
            crate::mesh::operator::mass_diagonal(
                &prep.surface,
                crate::mesh::operator::MassKind::Voronoi,
            )
        });
        let p = Fitter::new(&basis, w.as_deref())?.fit(&prep.d);
        let fit_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let r = basis_mat(&basis) * &p;
        let mut acc = ErrorAccumulator::new();
        for (f, dec) in frames_from_columns(anim, &prep.surface, &r).enumerate() {
            acc.add_frame(&anim.frame_positions(f), &dec);
        }
        let measure_seconds = t.elapsed().as_secs_f64();
        rows.push(AnalyzeRow {
            control_points: sel.constraints.handles.len(),
            error: acc.finish(diagonal),
            select_seconds,
            basis_seconds,
            fit_seconds,
            measure_seconds,
            rounds: sel.rounds,
        });
    }
    Ok(Analysis {
        vertices: anim.vertex_count(),
        welded_vertices: prep.surface.vertex_count(),
        fixed: fixed.len(),
        frames: anim.frame_count(),
        columns: prep.d.ncols() / 3,
        mode: prep.mode,
        diagonal,
        weld_seconds,
        operator_seconds,
        rows,
        warnings: prep
            .surface
            .warnings
            .iter()
            .map(|w| w.to_string())
            .collect(),
    })
}

//! Times the stages of opening an implicit-basis expressions file (development aid):
//! `cargo run --release --example prof_open FILE.fxz`.
use fxz::mesh::operator::{Energy, MassKind};
use fxz::solve::{BasisSolver, Constraints};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).ok_or("usage: prof_open FILE.fxz")?;
    let bytes = std::fs::read(&path)?;
    let t = Instant::now();
    let (model, _) = fxz::decode::parse(&bytes, &fxz::Limits::default())?;
    let t_parse = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let rest = fxz::decode::rest_positions(&model);
    let surface = fxz::decode::welded_surface(&model, &rest)?;
    let t_surface = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mass = MassKind::from_code(model.mass).ok_or("mass")?;
    let solver = BasisSolver::new(
        &surface,
        Energy {
            ks: model.ks,
            kb: model.kb,
            mass,
        },
    )?;
    let t_symbolic = t.elapsed().as_secs_f64();
    let c = Constraints {
        handles: model.handles.clone(),
        fixed: model.fixed.clone(),
    };
    let (m, k) = (model.handles.len(), model.target_count as usize);
    let p = vec![0.001f64; 3 * k * m];
    let t = Instant::now();
    let _ = solver.apply(&surface, &c, &p[..m], 1)?;
    let t_one = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let _ = solver.apply(&surface, &c, &p, 3 * k)?;
    let t_all = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let energy = Energy {
        ks: model.ks,
        kb: model.kb,
        mass,
    };
    let reduced = fxz::solve::ConstrainedSolver::new(&surface, energy, &c)?;
    let t_rsym = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let _ = reduced.apply(&p, 3 * k)?;
    let t_rall = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let _ = fxz::mesh::operator::energy_matrix(&surface, energy);
    let t_q = t.elapsed().as_secs_f64();
    println!(
        "Q_UU only: factor nnz {}, operator + symbolic {t_rsym:.3} s (Q alone {t_q:.3} s), factor + {} solves {t_rall:.3} s",
        reduced.factor_values(),
        3 * k
    );
    println!(
        "{path}: n {} m {m} K {k}, factor nnz {}: parse {t_parse:.3} s, surface {t_surface:.3} s, operator + symbolic {t_symbolic:.3} s, factor + 1 solve {t_one:.3} s, factor + {} solves {t_all:.3} s",
        model.welded_count(),
        solver.factor_values(),
        3 * k
    );
    Ok(())
}

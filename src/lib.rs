//! # fxz — facial and mesh animation codec
//!
//! fxz compresses morph-target and vertex-cache animation with the elastic surface model of
//! Yano & Harada (2009): a few control points drive the surface through precomputed
//! bi-Laplacian basis functions `B`, so each frame is `m` control-point displacements `P`
//! (`D = B P`) plus an optional quantised residual.
//!
//! Stages (one module each, data flows forward only): `io` (files) → `animation` (what
//! readers produce) → `mesh` (welded surface, operators) → `solve` (constraints, basis) →
//! `fit` (least squares, metrics) → `residual` (the encoder's residual integers) →
//! [`quant`] → [`format`](mod@format) (sections and bytes) → [`decode`] → `export` (glb,
//! caches) and `render`. Around them: `landmarks`, `muscle`, `clone`,
//! [`blend`] (the paper's sections 5–6), `report` (the CLI's JSON). Features: `solver`,
//! `encoder`, `io`, `render`, `report`, `cli` (see the README).
//!
//! ```
//! use fxz::mesh::{Surface, WeldOptions};
//! use fxz::mesh::operator::Energy;
//! use fxz::solve::{Constraints, build_basis};
//!
//! // A unit square of two triangles; vertex 0 is the control point, vertex 2 is fixed.
//! let rest = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
//! let tris = [[0, 1, 2], [0, 2, 3]];
//! let s = Surface::weld(&rest, &tris, &[], WeldOptions::default())?;
//! let c = Constraints { handles: vec![0], fixed: vec![2] };
//! let b = build_basis(&s, Energy::default(), &c)?;
//! assert!((b.get(1, 0) - 0.5).abs() < 1e-12);
//! # Ok::<(), fxz::Error>(())
//! ```
#![deny(missing_docs)]
#![forbid(unsafe_code)]

#[cfg(feature = "encoder")]
pub mod analysis;
#[cfg(feature = "encoder")]
pub mod animation;
pub mod basis;
pub mod blend;
#[cfg(feature = "encoder")]
pub mod clone;
#[cfg(feature = "encoder")]
pub mod compare;
pub mod decode;
#[cfg(feature = "encoder")]
pub mod encode;
pub mod entropy;
pub mod error;
#[cfg(feature = "io")]
pub mod export;
#[cfg(feature = "encoder")]
pub mod fit;
pub mod format;
#[cfg(feature = "io")]
pub mod io;
#[cfg(feature = "encoder")]
pub mod landmarks;
#[cfg(feature = "encoder")]
pub mod lattice;
pub mod limits;
// Nearest-point queries: the encoder's and the `REST` writer's mirror searches, which a
// decoder-only build writes too (`FileModel::to_sections`).
#[cfg(feature = "solver")]
pub mod mesh;
#[cfg(feature = "encoder")]
pub mod muscle;
pub(crate) mod nearest;
#[cfg(feature = "io")]
pub mod pack;
#[cfg(feature = "encoder")]
pub mod prepare;
pub mod quant;
#[cfg(feature = "render")]
pub mod render;
#[cfg(feature = "report")]
pub mod report;
#[cfg(feature = "encoder")]
mod residual;
#[cfg(feature = "solver")]
pub mod solve;
#[cfg(feature = "encoder")]
pub mod synth;

pub use decode::{Decoder, Info};
pub use error::{Error, Result};
pub use limits::Limits;

//! The crate's error type: one enum for every stage, each variant naming the place
//! (file, section, byte offset, vertex or face index) where the problem was found.

use thiserror::Error;

/// Result alias used across the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in fxz.
///
/// Variants are grouped by stage: geometry (bad meshes), solver (the basis could not be
/// built), format (a `.fxz` file is malformed), limits (a file asks for more than the caller
/// allows), usage (the caller passed inconsistent arguments) and I/O.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex}: coordinate {axis} is not finite ({value})")]
    NonFiniteVertex {
        /// Index of the vertex in the input.
        vertex: usize,
        /// 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// The offending value.
        value: f64,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error(
        "triangle {face}: vertex index {index} is out of range (mesh has {vertex_count} vertices)"
    )]
    IndexOutOfRange {
        /// Index of the triangle.
        face: usize,
        /// The bad vertex index.
        index: u64,
        /// Number of vertices.
        vertex_count: usize,
    },
    /// A triangle has (numerically) zero area, so its cotangents are undefined.
    #[error("triangle {face} ({a}, {b}, {c}) has zero area; its cotangent weights are undefined")]
    ZeroAreaTriangle {
        /// Index of the triangle (in the input).
        face: usize,
        /// First vertex.
        a: usize,
        /// Second vertex.
        b: usize,
        /// Third vertex.
        c: usize,
    },
    /// A per-frame or per-target array does not match the mesh.
    #[error("{what}: expected {expected} values, found {found}")]
    ShapeMismatch {
        /// What was being checked.
        what: String,
        /// Expected length.
        expected: usize,
        /// Actual length.
        found: usize,
    },
    /// The mesh has no triangles or no vertices.
    #[error("the mesh is empty ({what})")]
    EmptyMesh {
        /// What is missing.
        what: &'static str,
    },
    /// The control-point / fixed-vertex sets are inconsistent.
    #[error("constraints: {0}")]
    Constraint(String),
    /// The sparse factorisation failed (the system is not positive definite).
    #[error("solver: {0}")]
    Solver(String),
    /// A `.fxz` file is malformed: where, which rule it breaks, and the detail.
    #[error(transparent)]
    Format(#[from] crate::format::FormatError),
    /// The file needs a feature this build lacks (an implicit basis without the solver).
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// A file asks for more than the caller's [`crate::Limits`] allow.
    #[error("limit exceeded: {what} is {requested}, the limit is {limit}")]
    LimitExceeded {
        /// Which limit.
        what: &'static str,
        /// What the file asked for.
        requested: u64,
        /// The limit in force.
        limit: u64,
    },
    /// The caller passed an argument that cannot be used.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// An input file (glTF, OBJ, PC2, ...) could not be read.
    #[error("{path}: {message}")]
    Input {
        /// The file.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// An I/O error.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
}

impl Error {
    pub(crate) fn format(
        offset: u64,
        kind: crate::format::FormatErrorKind,
        detail: impl Into<String>,
    ) -> Self {
        Error::Format(crate::format::FormatError {
            offset,
            kind,
            detail: detail.into(),
        })
    }

    /// The rule a malformed file breaks, if this is a format error.
    pub fn format_kind(&self) -> Option<crate::format::FormatErrorKind> {
        match self {
            Error::Format(f) => Some(f.kind),
            _ => None,
        }
    }
    /// An [`Error::Input`] naming `path` (a file, or `<stdin>`).
    pub fn input(path: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Input {
            path: path.into(),
            message: message.into(),
        }
    }
}

//! Typed format errors: where a malformed `.fxz` breaks the spec (byte offset), which rule
//! (a [`FormatErrorKind`], one per kind of MUST in spec/FORMAT.md; `spec/vectors/invalid.json`
//! names the kind each invalid vector must produce), and a sentence of detail.

use std::fmt;

/// A `.fxz` file breaks a rule of spec/FORMAT.md.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("format error at byte {offset} ({kind}): {detail}")]
pub struct FormatError {
    /// Absolute byte offset where the problem was detected (0 when it is the file as a whole,
    /// such as a missing section).
    pub offset: u64,
    /// Which rule is broken.
    pub kind: FormatErrorKind,
    /// What exactly, naming the section, field, vertex or key.
    pub detail: String,
}

/// The rule a malformed file breaks. The names ([`FormatErrorKind::name`]) are stable: the
/// spec's table of error kinds (§3.1) and `spec/vectors/invalid.json` use them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum FormatErrorKind {
    /// The file is shorter than the 24-byte header (§3 step 1).
    TooShort,
    /// The first 8 bytes are not the signature (§3 step 2).
    BadSignature,
    /// The major version is not 2 (§3 step 3).
    UnsupportedVersion,
    /// A CRC-32 (header, table or section) does not match (§3 steps 4, 5, 7).
    Checksum,
    /// A reserved field or flag bit is not 0 (§3).
    Reserved,
    /// The section table is cut off, or a section lies outside the data area or does not
    /// tile it in table order (§3).
    Layout,
    /// Bytes follow the last section (§3).
    TrailingBytes,
    /// A tag appears twice in the table (§3).
    DuplicateSection,
    /// A required section this reader does not know (§3).
    UnknownRequiredSection,
    /// A section the file's kind needs is absent, or one it must not have is present (§4).
    MissingSection,
    /// An unknown compression code, lengths that disagree with it, or a zstd payload that is
    /// not exactly one frame of the stated size (§3 step 7).
    Compression,
    /// A field runs past the end of its section (§1).
    Truncated,
    /// Bytes are left over after a section's last field (§3 step 8).
    UnconsumedBytes,
    /// An `f64` or `f32` field is NaN or infinite (§1).
    NotFinite,
    /// A varint longer than 10 bytes or beyond 64 bits (§1).
    Varint,
    /// A field outside its allowed values, or counts that contradict each other (§4).
    InvalidValue,
    /// A stored integer with `|q| ≥ 2⁵²`, or a dequantised value beyond 2⁶⁴ (§1).
    IntegerRange,
    /// A range-coded stream that does not start with 0, holds fewer bytes than its symbols
    /// need, or does not end where its last symbol does (§1.2).
    RangeCoder,
    /// Text that is not UTF-8 (§4.9–4.11).
    Utf8,
    /// The implicit basis is undefined: a triangle with all corners at one point, or a
    /// component with free vertices and no constraint (§5 rules 1 and 5).
    UndefinedBasis,
}

impl FormatErrorKind {
    /// Every kind, in the order of the spec's table.
    pub const ALL: [FormatErrorKind; 20] = [
        FormatErrorKind::TooShort,
        FormatErrorKind::BadSignature,
        FormatErrorKind::UnsupportedVersion,
        FormatErrorKind::Checksum,
        FormatErrorKind::Reserved,
        FormatErrorKind::Layout,
        FormatErrorKind::TrailingBytes,
        FormatErrorKind::DuplicateSection,
        FormatErrorKind::UnknownRequiredSection,
        FormatErrorKind::MissingSection,
        FormatErrorKind::Compression,
        FormatErrorKind::Truncated,
        FormatErrorKind::UnconsumedBytes,
        FormatErrorKind::NotFinite,
        FormatErrorKind::Varint,
        FormatErrorKind::InvalidValue,
        FormatErrorKind::IntegerRange,
        FormatErrorKind::RangeCoder,
        FormatErrorKind::Utf8,
        FormatErrorKind::UndefinedBasis,
    ];

    /// The stable snake_case name (spec §3.1, `invalid.json`).
    pub fn name(self) -> &'static str {
        match self {
            FormatErrorKind::TooShort => "too_short",
            FormatErrorKind::BadSignature => "bad_signature",
            FormatErrorKind::UnsupportedVersion => "unsupported_version",
            FormatErrorKind::Checksum => "checksum",
            FormatErrorKind::Reserved => "reserved",
            FormatErrorKind::Layout => "layout",
            FormatErrorKind::TrailingBytes => "trailing_bytes",
            FormatErrorKind::DuplicateSection => "duplicate_section",
            FormatErrorKind::UnknownRequiredSection => "unknown_required_section",
            FormatErrorKind::MissingSection => "missing_section",
            FormatErrorKind::Compression => "compression",
            FormatErrorKind::Truncated => "truncated",
            FormatErrorKind::UnconsumedBytes => "unconsumed_bytes",
            FormatErrorKind::NotFinite => "not_finite",
            FormatErrorKind::Varint => "varint",
            FormatErrorKind::InvalidValue => "invalid_value",
            FormatErrorKind::IntegerRange => "integer_range",
            FormatErrorKind::RangeCoder => "range_coder",
            FormatErrorKind::Utf8 => "utf8",
            FormatErrorKind::UndefinedBasis => "undefined_basis",
        }
    }
}

impl fmt::Display for FormatErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

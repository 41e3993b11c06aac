//! Automatic control points and fixed regions (filled in below).

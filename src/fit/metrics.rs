//! Reconstruction error metrics, accumulated frame by frame: RMS, max and 99th percentile of
//! the per-vertex error length, the share of vertex samples under a threshold, and the
//! Karni–Gotsman error `KG = 100·‖A − Ã‖_F / ‖A − E(A)‖_F` (E(A): each frame's centroid).

/// Accumulates per-vertex errors over frames.
#[derive(Debug, Clone, Default)]
pub struct ErrorAccumulator {
    errors: Vec<f32>,
    /// False for [`ErrorAccumulator::max_only`]: the per-sample errors (4 bytes each, for the
    /// percentile and [`ErrorAccumulator::share_below`]) are not kept.
    keep: bool,
    samples: u64,
    sum_sq: f64,
    max: f64,
    centred_sq: f64,
}

/// Final error figures, in model units; divide by [`ErrorReport::diagonal`] for relative.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorReport {
    /// Number of vertex samples (vertices × frames).
    pub samples: u64,
    /// Root mean square of the per-vertex error length.
    pub rms: f64,
    /// Largest per-vertex error length.
    pub max: f64,
    /// 99th percentile of the per-vertex error length.
    pub p99: f64,
    /// Karni–Gotsman error, percent.
    pub kg_percent: f64,
    /// Bounding-box diagonal used for relative figures.
    pub diagonal: f64,
}

impl ErrorAccumulator {
    /// An empty accumulator.
    pub fn new() -> Self {
        ErrorAccumulator {
            keep: true,
            ..Self::default()
        }
    }

    /// An accumulator that keeps no per-sample errors: its report's `p99` is 0 and
    /// `share_below` counts nothing. For the encoder's step search, which reads only the max
    /// (ICT-FaceKit: 9 M samples, 36 MB a measurement otherwise).
    pub fn max_only() -> Self {
        Self::default()
    }

    /// Adds one frame: `original` and `decoded` positions, n × 3 row-major.
    pub fn add_frame(&mut self, original: &[f64], decoded: &[f64]) {
        let n = original.len() / 3;
        let mut c = [0.0f64; 3];
        for p in original.chunks_exact(3) {
            for a in 0..3 {
                c[a] += p[a];
            }
        }
        for x in &mut c {
            *x /= n.max(1) as f64;
        }
        for (p, q) in original.chunks_exact(3).zip(decoded.chunks_exact(3)) {
            let e2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
            // A non-finite decoded (or original) coordinate is an infinite error: NaN would
            // otherwise compare false against every bound and pass unseen.
            let e2 = if e2.is_nan() { f64::INFINITY } else { e2 };
            let e = e2.sqrt();
            if self.keep {
                self.errors.push(e as f32);
            }
            self.samples += 1;
            self.sum_sq += e2;
            if e > self.max {
                self.max = e;
            }
            self.centred_sq +=
                (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
        }
    }

    /// Adds another accumulator's samples (for frames measured in parallel).
    pub fn merge(&mut self, other: ErrorAccumulator) {
        self.errors.extend(other.errors);
        self.samples += other.samples;
        self.sum_sq += other.sum_sq;
        self.max = self.max.max(other.max);
        self.centred_sq += other.centred_sq;
    }

    /// Share of samples whose error is at most `threshold`.
    pub fn share_below(&self, threshold: f64) -> f64 {
        if self.errors.is_empty() {
            return 1.0;
        }
        let k = self
            .errors
            .iter()
            .filter(|&&e| (e as f64) <= threshold)
            .count();
        k as f64 / self.errors.len() as f64
    }

    /// Final figures; `diagonal` is the bounding-box diagonal for relative values.
    pub fn finish(&self, diagonal: f64) -> ErrorReport {
        let s = self.samples as usize;
        let mut sorted = self.errors.clone();
        let p99 = if sorted.is_empty() {
            0.0
        } else {
            let k = ((sorted.len() as f64) * 0.99).ceil() as usize;
            let k = k.clamp(1, sorted.len()) - 1;
            let (_, v, _) = sorted.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
            *v as f64
        };
        ErrorReport {
            samples: s as u64,
            rms: if s == 0 {
                0.0
            } else {
                (self.sum_sq / s as f64).sqrt()
            },
            max: self.max,
            p99,
            kg_percent: if self.centred_sq > 0.0 {
                100.0 * (self.sum_sq / self.centred_sq).sqrt()
            } else {
                0.0
            },
            diagonal,
        }
    }
}

impl ErrorReport {
    /// RMS relative to the diagonal.
    pub fn rms_rel(&self) -> f64 {
        rel(self.rms, self.diagonal)
    }
    /// Max relative to the diagonal.
    pub fn max_rel(&self) -> f64 {
        rel(self.max, self.diagonal)
    }
    /// 99th percentile relative to the diagonal.
    pub fn p99_rel(&self) -> f64 {
        rel(self.p99, self.diagonal)
    }
}

fn rel(x: f64, d: f64) -> f64 {
    if d > 0.0 { x / d } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_decoded_values_are_infinite_errors() {
        let original = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut acc = ErrorAccumulator::new();
            acc.add_frame(&original, &[0.0, 0.0, 0.0, bad, 0.0, 0.0]);
            let r = acc.finish(1.0);
            assert_eq!(r.max, f64::INFINITY, "decoded {bad}");
            assert!(!(r.max <= 1e-12), "a bound check must fail for {bad}");
            assert!(acc.share_below(1.0) < 1.0);
        }
        let mut acc = ErrorAccumulator::new();
        acc.add_frame(&original, &original);
        assert_eq!(acc.finish(1.0).max, 0.0);
    }

    #[test]
    fn max_only_agrees_with_the_full_accumulator_on_max_rms_and_kg() {
        let original = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0, 0.0];
        let decoded = [0.1, 0.0, 0.0, 1.0, 0.3, 0.0, 0.0, 2.0, -0.2];
        let (mut full, mut lean) = (ErrorAccumulator::new(), ErrorAccumulator::max_only());
        for _ in 0..3 {
            full.add_frame(&original, &decoded);
            lean.add_frame(&original, &decoded);
        }
        let (a, b) = (full.finish(1.0), lean.finish(1.0));
        assert!((a.max - 0.3).abs() < 1e-12, "{}", a.max);
        assert_eq!(
            (a.max, a.rms, a.kg_percent, a.samples),
            (b.max, b.rms, b.kg_percent, b.samples)
        );
        assert_eq!(b.samples, 9);
        assert!(a.p99 > 0.0 && b.p99 == 0.0);
    }
}

//! The signals between two samples.

/// How inputs and outputs are held between two samples of a log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Interp {
    /// The value at `t_k` until `t_{k+1}` (what a sampled rig does). The default.
    #[default]
    ZeroOrderHold,
    /// The straight line from the sample at `t_k` to the one at `t_{k+1}`.
    Linear,
}

impl Interp {
    /// The name used on the command line: `zoh` or `linear`.
    pub fn name(self) -> &'static str {
        match self {
            Interp::ZeroOrderHold => "zoh",
            Interp::Linear => "linear",
        }
    }

    /// `out = v(t)` between `(t0, v0)` and `(t1, v1)`; `t` outside `[t0, t1]` is clamped
    /// to it. Zero-order hold gives `v0` on the whole interval (at `t1` the next interval
    /// takes over); linear gives `v0` at `t0` and `v1` at `t1` exactly.
    ///
    /// Only the first `out.len()` entries of `v0` and `v1` are read.
    pub fn eval(self, t0: f64, v0: &[f64], t1: f64, v1: &[f64], t: f64, out: &mut [f64]) {
        match self {
            Interp::ZeroOrderHold => out.copy_from_slice(&v0[..out.len()]),
            Interp::Linear => {
                let h = t1 - t0;
                let l = if h > 0.0 {
                    ((t - t0) / h).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                // (1 − λ) a + λ b rather than a + λ (b − a): exact at both ends.
                for ((o, a), b) in out.iter_mut().zip(v0).zip(v1) {
                    *o = (1.0 - l) * a + l * b;
                }
            }
        }
    }
}

/// An unknown name for an [`Interp`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown interpolation `{0}`: use `zoh` (zero-order hold, the default) or `linear`")]
pub struct ParseInterpError(pub String);

impl std::str::FromStr for Interp {
    type Err = ParseInterpError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "zoh" | "zero-order-hold" | "hold" => Ok(Interp::ZeroOrderHold),
            "linear" | "lin" => Ok(Interp::Linear),
            _ => Err(ParseInterpError(s.to_string())),
        }
    }
}

impl std::fmt::Display for Interp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The interval between two consecutive samples `(t0, u0, y0)` and `(t1, u1, y1)`: gives
/// `u(t)` and `y(t)` for `t` in `[t0, t1]` under an [`Interp`]. Borrowed, `Copy`, no
/// allocation.
#[derive(Debug, Clone, Copy)]
pub struct Segment<'a> {
    /// How the values are held.
    pub interp: Interp,
    /// Start time.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// Inputs at `t0`.
    pub u0: &'a [f64],
    /// Outputs at `t0`.
    pub y0: &'a [f64],
    /// Inputs at `t1`.
    pub u1: &'a [f64],
    /// Outputs at `t1`.
    pub y1: &'a [f64],
}

impl<'a> Segment<'a> {
    /// The interval from the sample at `t0` to the one at `t1`.
    pub fn new(
        interp: Interp,
        t0: f64,
        u0: &'a [f64],
        y0: &'a [f64],
        t1: f64,
        u1: &'a [f64],
        y1: &'a [f64],
    ) -> Self {
        Segment {
            interp,
            t0,
            t1,
            u0,
            y0,
            u1,
            y1,
        }
    }

    /// `out = u(t)` (see [`Interp::eval`]).
    pub fn u_at(&self, t: f64, out: &mut [f64]) {
        self.interp.eval(self.t0, self.u0, self.t1, self.u1, t, out);
    }

    /// `out = y(t)` (see [`Interp::eval`]).
    pub fn y_at(&self, t: f64, out: &mut [f64]) {
        self.interp.eval(self.t0, self.y0, self.t1, self.y1, t, out);
    }
}

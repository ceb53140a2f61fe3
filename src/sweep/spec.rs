//! What a sweep varies, and the draws of one run.
//!
//! A specification is `TARGET=DISTRIBUTION`:
//!
//! | specification | what one run draws |
//! |---|---|
//! | `x0_hat=ball(r)` | `x̂(0) = x(0) + e`, `e` uniform in the ball of radius `r` (every state) |
//! | `x0_hat=box(lo,hi)` | each state's error `e_i` uniform in `[lo, hi]` |
//! | `x0_hat=rel(r)` | `x̂_i(0) = x_i(0) (1 ± r)`, the sign drawn per state (a relative error `r`) |
//! | `x3_hat=uniform(lo,hi)` | the error of state `x3` alone uniform in `[lo, hi]` (the others as the scenario says) |
//! | `R=uniform(lo,hi)` | the plant's parameter `R` uniform in `[lo, hi]` (the observer keeps the model's) |
//!
//! A size may list levels separated by `|` (`x0_hat=ball(0.1|1|10|100)`): run `k` uses level
//! `k mod L`, so every level gets the same number of runs and the success rate per level is
//! the curve against the initial error. Noise seeds are drawn per run whenever the scenario
//! has `[noise]`. The draws of run `k` are a function of the sweep's seed and `k` only (a
//! ChaCha8 stream per run), never of the thread or the shard that runs it.

use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A distribution of a draw.
#[derive(Clone, Debug, PartialEq)]
pub enum Distribution {
    /// Uniform in the ball of radius `r` (every state at once).
    Ball(Vec<f64>),
    /// Each entry uniform in `[lo, hi]`.
    Box(Vec<(f64, f64)>),
    /// A relative error of size `r`, the sign drawn per entry.
    Rel(Vec<f64>),
    /// Uniform in `[lo, hi]`.
    Uniform(Vec<(f64, f64)>),
}

impl Distribution {
    /// Number of levels.
    pub fn levels(&self) -> usize {
        match self {
            Distribution::Ball(v) | Distribution::Rel(v) => v.len(),
            Distribution::Box(v) | Distribution::Uniform(v) => v.len(),
        }
    }

    /// The size of level `l`, as a person reads it (`0.1`, `[-1, 1]`).
    pub fn level_text(&self, l: usize) -> String {
        match self {
            Distribution::Ball(v) | Distribution::Rel(v) => crate::escape::num(v[l]),
            Distribution::Box(v) | Distribution::Uniform(v) => format!(
                "[{}, {}]",
                crate::escape::num(v[l].0),
                crate::escape::num(v[l].1)
            ),
        }
    }

    /// A number that orders the levels (the radius, or the half-width).
    pub fn level_size(&self, l: usize) -> f64 {
        match self {
            Distribution::Ball(v) | Distribution::Rel(v) => v[l],
            Distribution::Box(v) | Distribution::Uniform(v) => v[l].0.abs().max(v[l].1.abs()),
        }
    }
}

/// What is varied.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    /// The initial estimate of every state.
    InitialEstimate,
    /// The initial estimate of state `i` (0-based).
    StateEstimate(usize),
    /// A parameter of the plant, by name.
    PlantParameter(String),
}

/// One `--vary` specification.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    /// What.
    pub target: Target,
    /// How.
    pub distribution: Distribution,
    /// The text it was parsed from.
    pub text: String,
}

/// A bad specification: the text and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("--vary `{text}`: {why}")]
pub struct SpecError {
    /// The specification.
    pub text: String,
    /// Why it is refused.
    pub why: String,
}

impl Vary {
    /// Parses `TARGET=DISTRIBUTION` against the model's state and parameter names.
    ///
    /// # Errors
    ///
    /// An unknown target (with the names that exist), an unknown distribution, a wrong number
    /// of arguments, an empty range (`lo ≥ hi`), a negative or non-finite size, or a
    /// distribution that does not fit the target.
    pub fn parse(text: &str, states: &[&str], parameters: &[&str]) -> Result<Vary, SpecError> {
        let err = |why: String| SpecError {
            text: text.to_string(),
            why,
        };
        let (target, dist) = text
            .split_once('=')
            .ok_or_else(|| err("expected TARGET=DISTRIBUTION, e.g. x0_hat=ball(0.5)".into()))?;
        let target = target.trim();
        let target = if target == "x0_hat" {
            Target::InitialEstimate
        } else if let Some(i) = target
            .strip_suffix("_hat")
            .and_then(|s| states.iter().position(|x| *x == s))
        {
            Target::StateEstimate(i)
        } else if parameters.contains(&target) {
            Target::PlantParameter(target.to_string())
        } else {
            return Err(err(format!(
                "unknown target `{target}`: use x0_hat, a state's estimate ({}) or a parameter ({})",
                states
                    .iter()
                    .map(|s| format!("{s}_hat"))
                    .collect::<Vec<_>>()
                    .join(", "),
                if parameters.is_empty() {
                    "the model has none".to_string()
                } else {
                    parameters.join(", ")
                }
            )));
        };
        let dist = dist.trim();
        let (name, args) = dist
            .strip_suffix(')')
            .and_then(|d| d.split_once('('))
            .ok_or_else(|| err(format!("`{dist}` is not NAME(ARGS), e.g. ball(0.5)")))?;
        let levels: Vec<&str> = args.split('|').collect();
        let number = |s: &str| -> Result<f64, SpecError> {
            let v: f64 = s
                .trim()
                .parse()
                .map_err(|_| err(format!("`{}` is not a number", s.trim())))?;
            if !v.is_finite() {
                return Err(err(format!("`{}` is not finite", s.trim())));
            }
            Ok(v)
        };
        let size = |s: &str| -> Result<f64, SpecError> {
            let v = number(s)?;
            if v < 0.0 {
                return Err(err(format!("a size cannot be negative, got {v}")));
            }
            Ok(v)
        };
        let range = |s: &str| -> Result<(f64, f64), SpecError> {
            let parts: Vec<&str> = s.split(',').collect();
            let [lo, hi] = parts.as_slice() else {
                return Err(err(format!("`{name}` takes two numbers lo,hi, got `{s}`")));
            };
            let (lo, hi) = (number(lo)?, number(hi)?);
            if lo >= hi {
                return Err(err(format!(
                    "empty range: lo = {lo} is not below hi = {hi}"
                )));
            }
            Ok((lo, hi))
        };
        let distribution = match name.trim() {
            "ball" => Distribution::Ball(levels.iter().map(|s| size(s)).collect::<Result<_, _>>()?),
            "rel" => Distribution::Rel(levels.iter().map(|s| size(s)).collect::<Result<_, _>>()?),
            "box" => Distribution::Box(levels.iter().map(|s| range(s)).collect::<Result<_, _>>()?),
            "uniform" => {
                Distribution::Uniform(levels.iter().map(|s| range(s)).collect::<Result<_, _>>()?)
            }
            other => {
                return Err(err(format!(
                "unknown distribution `{other}`: use ball(r), box(lo,hi), rel(r) or uniform(lo,hi)"
            )))
            }
        };
        let fits = match (&target, &distribution) {
            (Target::InitialEstimate, Distribution::Uniform(_)) => {
                Err("x0_hat takes ball(r), box(lo,hi) or rel(r); uniform(lo,hi) is for one state or a parameter")
            }
            (Target::StateEstimate(_) | Target::PlantParameter(_), Distribution::Ball(_) | Distribution::Box(_) | Distribution::Rel(_)) => {
                Err("one state or a parameter takes uniform(lo,hi)")
            }
            _ => Ok(()),
        };
        fits.map_err(|w| err(w.to_string()))?;
        Ok(Vary {
            target,
            distribution,
            text: text.to_string(),
        })
    }
}

/// The draws of one run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Draw {
    /// The run's index.
    pub run: usize,
    /// The level of each specification (0 when it has one).
    pub levels: Vec<usize>,
    /// The initial estimate.
    pub x0_hat: Vec<f64>,
    /// Plant parameters drawn: (name, value).
    pub parameters: Vec<(String, f64)>,
    /// The noise seed of the run.
    pub noise_seed: u64,
}

/// The random stream of run `k` of a sweep with seed `seed`.
pub fn stream(seed: u64, k: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(k as u64);
    rng
}

/// The draws of run `k`: start from the scenario's `x0` and `x0_hat`, apply each
/// specification in order.
pub fn draw(vary: &[Vary], seed: u64, k: usize, x0: &[f64], x0_hat: &[f64]) -> Draw {
    let mut rng = stream(seed, k);
    let n = x0.len();
    let mut x0_hat = x0_hat.to_vec();
    let mut parameters = Vec::new();
    let mut levels = Vec::new();
    for v in vary {
        let l = k % v.distribution.levels();
        levels.push(l);
        match (&v.target, &v.distribution) {
            (Target::InitialEstimate, Distribution::Ball(r)) => {
                // Uniform in the ball: a Gaussian direction, radius r·u^(1/n).
                let mut d: Vec<f64> = (0..n)
                    .map(|_| {
                        rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng)
                    })
                    .collect();
                let norm = d
                    .iter()
                    .map(|x: &f64| x * x)
                    .sum::<f64>()
                    .sqrt()
                    .max(1e-300);
                let radius = r[l] * rng.random::<f64>().powf(1.0 / n.max(1) as f64);
                for (xh, (di, x)) in x0_hat.iter_mut().zip(d.iter_mut().zip(x0)) {
                    *xh = x + radius * *di / norm;
                }
            }
            (Target::InitialEstimate, Distribution::Box(b)) => {
                let (lo, hi) = b[l];
                for (xh, x) in x0_hat.iter_mut().zip(x0) {
                    *xh = x + rng.random_range(lo..hi);
                }
            }
            (Target::InitialEstimate, Distribution::Rel(r)) => {
                for (xh, x) in x0_hat.iter_mut().zip(x0) {
                    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                    *xh = x * (1.0 + sign * r[l]);
                }
            }
            (Target::StateEstimate(i), Distribution::Uniform(u)) => {
                let (lo, hi) = u[l];
                x0_hat[*i] = x0[*i] + rng.random_range(lo..hi);
            }
            (Target::PlantParameter(name), Distribution::Uniform(u)) => {
                let (lo, hi) = u[l];
                parameters.push((name.clone(), rng.random_range(lo..hi)));
            }
            // `Vary::parse` refuses the other pairs.
            _ => {}
        }
    }
    Draw {
        run: k,
        levels,
        x0_hat,
        parameters,
        noise_seed: rng.random(),
    }
}

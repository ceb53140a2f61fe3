//! Shared test helpers: the bundled models and the comparison with the paper's prints.
#![allow(dead_code, clippy::needless_range_loop)]

use gpebo::expr::Expr;
use gpebo::immersion::{immerse, Immersion, Options};
use gpebo::model::Model;

/// A bundled model by name.
pub fn model(name: &str) -> Model {
    gpebo::model::resolve(name).unwrap_or_else(|e| panic!("{name}: {}", e.one_line()))
}

/// The immersion found from scratch (ignoring `[proposed]`).
pub fn automatic(m: &Model) -> Immersion {
    immerse(
        m,
        &Options {
            use_proposed: false,
            ..Options::default()
        },
    )
    .unwrap()
}

/// A disagreement between gpebo's immersion and the paper's print.
#[derive(Debug, PartialEq)]
pub enum Mismatch {
    /// A paper coordinate with no gpebo coordinate of which it is a positive multiple.
    Coordinate(String),
    /// `W[row][col]` (1-based, in the paper's coordinates) differs: (gpebo, paper).
    W(usize, usize, String, String),
    /// `L[row]` differs.
    L(usize, String, String),
}

/// Compares gpebo's automatic immersion with the paper's print (the model's `[proposed]`
/// block, taken from the paper), up to a positive scale and the order of the coordinates.
pub fn compare_with_paper(m: &Model) -> Vec<Mismatch> {
    let im = automatic(m);
    let p = m
        .proposed
        .clone()
        .expect("a [proposed] block with the paper's print");
    let (pw, pl) = (p.w.expect("paper W"), p.l.expect("paper L"));
    let n = m.n();
    let mut out = Vec::new();
    assert_eq!(
        im.phi.len(),
        p.phi.len(),
        "gpebo and the paper use different numbers of coordinates"
    );
    // perm[k] = gpebo coordinate index for paper coordinate k; scale: paper = c * gpebo.
    let mut map: Vec<(usize, Expr)> = Vec::new();
    for pphi in &p.phi {
        let found = im.phi.iter().enumerate().find_map(|(k, c)| {
            let ratio = pphi.div(&c.expr).ok()?;
            let r = ratio.as_constant().map(|_| ratio.clone()).or_else(|| {
                // parameter-only ratio, e.g. 1/(2k): evaluate its sign with the model's values
                let v = ratio.eval(&m.parameter_values());
                (v.is_finite() && !ratio.symbols().iter().any(|s| m.states.contains(s)))
                    .then(|| ratio.clone())
            })?;
            (r.eval(&m.parameter_values()) > 0.0).then_some((k, r))
        });
        match found {
            Some(f) => map.push(f),
            None => out.push(Mismatch::Coordinate(pphi.to_text(&m.symbols))),
        }
    }
    if !out.is_empty() {
        return out;
    }
    // index of gpebo's z for paper's z row r, and the scale s_r with z_paper_r = s_r * z_gpebo
    let idx = |r: usize| {
        if r < n {
            (r, Expr::one())
        } else {
            (n + map[r - n].0, map[r - n].1.clone())
        }
    };
    let nz = n + p.phi.len();
    for r in 0..nz {
        let (gr, sr) = idx(r);
        for c in 0..nz {
            let (gc, sc) = idx(c);
            // W_paper[r][c] = s_r * W[gr][gc] / s_c
            let mine = im.w[gr][gc].mul(&sr).unwrap().div(&sc).unwrap();
            if mine != pw[r][c] {
                out.push(Mismatch::W(
                    r + 1,
                    c + 1,
                    mine.to_text(&m.symbols),
                    pw[r][c].to_text(&m.symbols),
                ));
            }
        }
        let mine = im.l[gr].mul(&sr).unwrap();
        if mine != pl[r] {
            out.push(Mismatch::L(
                r + 1,
                mine.to_text(&m.symbols),
                pl[r].to_text(&m.symbols),
            ));
        }
    }
    out
}

/// A tmpfs of `kib` KiB mounted at `at` (a new empty folder), unmounted when the guard
/// drops; `None` with a note where mounting is not allowed (not root), so that a
/// full-device test is skipped rather than failed there.
pub fn small_tmpfs(at: &std::path::Path, kib: u64) -> Option<Tmpfs> {
    std::fs::create_dir_all(at).unwrap();
    let m = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
        .arg(at)
        .output();
    if !matches!(&m, Ok(o) if o.status.success()) {
        eprintln!("skipped the full device: cannot mount a tmpfs here ({m:?})");
        return None;
    }
    Some(Tmpfs(at.to_path_buf()))
}

/// A mounted tmpfs (see [`small_tmpfs`]).
pub struct Tmpfs(std::path::PathBuf);

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

/// The double-well Duffing oscillator measured in position (Guckenheimer & Holmes, Sec. 2.2):
/// `W = [[0, 1], [1, −0.3]]` is constant with the eigenvalue `(−0.3 + √4.09)/2 = 0.861`, so
/// `Φ = e^{Wt}` grows. A textbook model of the kind users bring, written into `dir` as
/// `duffing.toml`.
pub fn write_duffing(dir: &std::path::Path) {
    std::fs::write(
        dir.join("duffing.toml"),
        "name = \"Duffing\"\nstates = [\"x1\", \"x2\"]\ninputs = [\"u\"]\noutputs = [\"y\"]\n\
         [parameters]\ndelta = 0.3\nalpha = -1.0\nbeta = 1.0\n\
         [dynamics]\nx1 = 'x2'\nx2 = '-delta*x2 - alpha*x1 - beta*x1^3 + u'\n[output]\ny = 'x1'\n",
    )
    .unwrap();
}

/// The rate `r` of the note "… about e^(r t) …" that blames the growth of `Φ`.
pub fn growth_rate_in(text: &str) -> f64 {
    text.split("about e^(")
        .nth(1)
        .and_then(|r| r.split(" t)").next())
        .and_then(|r| r.parse().ok())
        .unwrap_or_else(|| panic!("no growth rate in {text}"))
}

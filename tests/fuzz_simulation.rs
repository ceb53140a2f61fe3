//! A bounded fuzz run of the simulation itself: bundled scenarios with random numbers in
//! place of their numbers (initial states, observer states, gains, steps), resolved and run
//! for a few hundred steps. Each must give a result or a located error, never a panic, and a
//! run that fails names a signal or a reason and a time within the horizon.

use gpebo::simulation::setup::Method;
use gpebo::simulation::{run, Recorder, Scenario, ScenarioFile};
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::sync::Arc;

const VALUES: [&str; 12] = [
    "0.0", "-1.0", "1e6", "1e-9", "-1e-300", "1e300", "0.5", "3.0", "-0.25", "1e-12", "100.0",
    "2.0",
];

/// Replaces one random number of `text` (a run of digits with `.`/`e`/`-`) by a value.
fn mutate(rng: &mut rand_chacha::ChaCha8Rng, text: &str) -> String {
    let bytes = text.as_bytes();
    let starts: Vec<usize> = (1..bytes.len())
        .filter(|&i| {
            bytes[i].is_ascii_digit()
                && !bytes[i - 1].is_ascii_alphanumeric()
                && bytes[i - 1] != b'.'
                && bytes[i - 1] != b'_'
        })
        .filter(|&i| {
            // Only numbers after `=` or inside a list, not in expressions' quotes.
            let line_start = text[..i].rfind('\n').map_or(0, |p| p + 1);
            let line = &text[line_start..i];
            !line.contains('\'') && !line.trim_start().starts_with('#') && line.contains('=')
        })
        .collect();
    if starts.is_empty() {
        return text.to_string();
    }
    let s = starts[rng.random_range(0..starts.len())];
    let e = s + bytes[s..]
        .iter()
        .position(|b| !(b.is_ascii_digit() || *b == b'.' || *b == b'e' || *b == b'-'))
        .unwrap_or(bytes.len() - s);
    let v = VALUES[rng.random_range(0..VALUES.len())];
    format!("{}{}{}", &text[..s], v, &text[e..])
}

#[test]
fn mutated_scenarios_run_or_fail_cleanly() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let mut paths: Vec<_> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    let (mut ran, mut failed_runs, mut rejected) = (0, 0, 0);
    for p in &paths {
        let base = std::fs::read_to_string(p).unwrap();
        for _ in 0..12 {
            let mut text = base.clone();
            for _ in 0..rng.random_range(1..4) {
                text = mutate(&mut rng, &text);
            }
            let label = p.display().to_string();
            let outcome = std::panic::catch_unwind(|| {
                let file = match ScenarioFile::parse(
                    &label,
                    Arc::new(text.clone()),
                    Some(Path::new("scenarios")),
                ) {
                    Ok(f) => f,
                    Err(e) => return Err(e.message.clone()),
                };
                let mut sc = match Scenario::resolve(file) {
                    Ok(s) => s,
                    Err(e) => return Err(e.to_string()),
                };
                // A few hundred steps at most.
                let step = match sc.method {
                    Method::Rk4 { dt } => dt,
                    _ => sc.sample,
                };
                sc.t_end = sc.t_end.min(300.0 * step).min(20.0 * sc.sample).max(step);
                let mut rec = Recorder::default();
                let (_, result) = run(&sc, &mut [&mut rec]);
                Ok((result, sc.t_end, rec))
            });
            match outcome {
                Err(_) => panic!("{label}: panicked on\n{text}"),
                Ok(Err(msg)) => {
                    assert!(!msg.is_empty());
                    rejected += 1;
                }
                Ok(Ok((Ok(()), _, rec))) => {
                    assert!(
                        rec.data.iter().all(|v| v.is_finite()),
                        "{label}: a successful run recorded a non-finite value"
                    );
                    ran += 1;
                }
                Ok(Ok((Err(e), t_end, _))) => {
                    assert!(!e.to_string().is_empty());
                    if let Some(t) = e.time() {
                        assert!(t <= t_end + 1e-9, "{label}: {e} after the horizon {t_end}");
                    }
                    failed_runs += 1;
                }
            }
        }
    }
    // The campaign exercises all three outcomes.
    assert!(
        ran > 10 && failed_runs > 0 && rejected > 0,
        "{ran} ran, {failed_runs} failed, {rejected} rejected"
    );
}

//! A bounded fuzz run inside the normal test suite: random mutations of the bundled model and
//! scenario files through the loaders and the design stage must give a result or an error,
//! never a panic. (The sustained campaign uses the cargo-fuzz targets in `fuzz/`.)

use rand::{Rng, SeedableRng};
use std::sync::Arc;

const TOKENS: [&str; 24] = [
    "x1",
    "y",
    "u",
    "^",
    "^64",
    "(",
    ")",
    "*",
    "/",
    "-",
    "+",
    "sin(",
    "1e400",
    "0",
    "'",
    "\"",
    "[",
    "]",
    "=",
    "\n",
    "[dynamics]",
    "nan",
    "1/(x2-x2)",
    "#",
];

fn mutate(rng: &mut rand_chacha::ChaCha8Rng, text: &str) -> String {
    let mut s: Vec<char> = text.chars().collect();
    for _ in 0..rng.random_range(1..6) {
        if s.is_empty() {
            break;
        }
        let at = rng.random_range(0..s.len());
        match rng.random_range(0..3) {
            0 => {
                let tok = TOKENS[rng.random_range(0..TOKENS.len())];
                for (k, c) in tok.chars().enumerate() {
                    s.insert((at + k).min(s.len()), c);
                }
            }
            1 => {
                let end = (at + rng.random_range(1..8)).min(s.len());
                s.drain(at..end);
            }
            _ => {
                let b = rng.random_range(0..s.len());
                s.swap(at, b);
            }
        }
    }
    s.into_iter().collect()
}

#[test]
fn mutated_models_never_panic() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut loaded = 0;
    for round in 0..40 {
        for (name, text) in gpebo::model::bundled::MODELS {
            let m = mutate(&mut rng, text);
            let r = std::panic::catch_unwind(|| {
                if let Ok(model) = gpebo::model::parse_model(name, Arc::new(m.clone())) {
                    let _ = gpebo::design::design(
                        &model,
                        &gpebo::immersion::Options {
                            points: 8,
                            ..Default::default()
                        },
                    );
                    return true;
                }
                false
            });
            match r {
                Ok(l) => loaded += usize::from(l),
                Err(_) => panic!("round {round}, {name}: panic on\n{m}"),
            }
        }
    }
    assert!(loaded > 0, "some mutants should still load");
}

#[test]
fn mutated_scenarios_never_panic() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let texts: Vec<String> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| {
            std::fs::read_to_string(e.unwrap().path())
                .unwrap()
                .replace("model = \"../models/", "model = \"")
                .replace(".toml\"", "\"")
        })
        .collect();
    for round in 0..30 {
        for t in &texts {
            let m = mutate(&mut rng, t);
            let r = std::panic::catch_unwind(|| {
                if let Ok(f) =
                    gpebo::simulation::ScenarioFile::parse("s.toml", Arc::new(m.clone()), None)
                {
                    let _ = gpebo::simulation::Scenario::resolve(f);
                }
            });
            assert!(r.is_ok(), "round {round}: panic on\n{m}");
        }
    }
}

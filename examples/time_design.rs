//! Times `design` on a bundled model with a given number of verification points.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("maglev", String::as_str);
    let points: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(64);
    let m = gpebo::model::resolve(name).unwrap();
    let opts = gpebo::immersion::Options {
        points,
        ..Default::default()
    };
    let n = 200;
    let t = std::time::Instant::now();
    for _ in 0..n {
        std::hint::black_box(gpebo::design::design(&m, &opts).unwrap());
    }
    println!(
        "{name} points={points}: {:.1} us",
        t.elapsed().as_secs_f64() / n as f64 * 1e6
    );
}

use gpebo::immersion::{immerse, Options};
fn main() {
    for p in std::env::args().skip(1) {
        let m = match gpebo::model::load_model(std::path::Path::new(&p)) {
            Ok(m) => m,
            Err(e) => {
                println!("{}", e.one_line());
                continue;
            }
        };
        let opts = Options {
            use_proposed: std::env::var("PROP").is_ok(),
            ..Default::default()
        };
        match immerse(&m, &opts) {
            Ok(im) => {
                println!("== {} n_z={}", m.name, im.nz());
                for c in &im.phi {
                    println!("  phi: {}", c.expr.to_text(&m.symbols));
                }
                for r in &im.w {
                    println!(
                        "  W: [{}]",
                        r.iter()
                            .map(|e| e.to_text(&m.symbols))
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                }
                println!(
                    "  L: [{}]",
                    im.l.iter()
                        .map(|e| e.to_text(&m.symbols))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                println!("  {:?}", im.verification);
            }
            Err(e) => println!("== {}: {e:?}", m.name),
        }
    }
}

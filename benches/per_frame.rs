//! Frame by frame, what the timedemo folds into its quantiles: each timed frame's time, its
//! views-and-morphs and strip stages, and the morphs kept after it; first, where the frame's
//! pixmap starts within a 64-byte cache line. For telling frames that make morphs from those
//! that find them kept (the sway retraces its path from frame 16 of 30).
//!
//! `cargo bench --bench per_frame -- SCENE [FRAMES [nomorph]]` (default 30 frames, morphing;
//! the timedemo's sway at 1280×720, one untimed warm-up frame first, as `timedemo::run`).
use spritewalk::frame::{RenderOptions, Renderer};
use spritewalk::timedemo::{camera_at, Path};
use std::time::Instant;

fn main() {
    // `cargo bench` passes `--bench`; a plain `cargo bench` (or another bench's filter) names
    // no scene file, and then nothing is run.
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    // Where a pixmap starts depends on what the heap holds: one made first, and the frame's.
    let line = |pm: &tiny_skia::Pixmap| pm.data().as_ptr() as usize % 64;
    let first = tiny_skia::Pixmap::new(1280, 720).expect("non-zero size");
    let Some(file) = args.first().map(std::path::PathBuf::from).filter(|p| p.is_file()) else {
        eprintln!("per_frame: usage: per_frame SCENE [FRAMES [nomorph]]");
        return;
    };
    let scene = spritewalk::scene::load(&file).unwrap_or_else(|e| {
        eprintln!("per_frame: {e}");
        std::process::exit(1)
    });
    let frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(30);
    let mut r = Renderer::new(&scene);
    r.options = RenderOptions { morph: args.get(2).is_none_or(|s| s != "nomorph"), ..RenderOptions::default() };
    let mut pm = tiny_skia::Pixmap::new(1280, 720).expect("non-zero size");
    println!(
        "pixmap data starts {} bytes past a 64-byte line ({} for one made before the scene was loaded)",
        line(&pm),
        line(&first)
    );
    drop(first);
    r.render_into(&scene, &camera_at(&scene, Path::Sway, 0), &mut pm);
    let ms = |ns: u64| ns as f64 / 1e6;
    println!("frame     ms  views  strips  morphs kept (MiB)");
    for i in 1..=frames {
        let t = Instant::now();
        r.render_into(&scene, &camera_at(&scene, Path::Sway, i), &mut pm);
        let total = t.elapsed().as_secs_f64() * 1000.0;
        let s = r.stats.times;
        let mib = r.stats.morph_cache_bytes as f64 / (1 << 20) as f64;
        println!("{i:5} {total:6.2} {:6.2} {:7.2} {mib:8.0}", ms(s.views), ms(s.strips));
    }
}

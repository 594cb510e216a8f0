//! The shortest time of one view morph per mip level, over many: on a shared machine other
//! work only adds time, so the minimum (and the median of the minima of interleaved runs, as
//! `benches/morph_ab.sh` takes them) compares two builds where a frame's median cannot.
//!
//! `cargo bench --bench morph_min -- ASSET [layers|bare] [REPS]`: the depth-based morph of
//! ASSET (a sprite folder with depth; by default the committed statue) between views 3 and 4, at fractions 0.30–0.34, levels
//! 0–2, one thread's worth (run it with `RAYON_NUM_THREADS=1`). `bare` morphs without the
//! normal and depth layers, as the frame does for the albedo-only modes.
use spritewalk::asset::SpriteAsset;
use spritewalk::morph::{self, Between, MorphParams};
use std::time::Instant;

fn main() {
    // `cargo bench` passes `--bench`, and a plain `cargo bench` nothing more (then the
    // committed statue); `cargo bench -- FILTER` passes the other benches' filter, which
    // names no asset folder (then nothing is run).
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let statue = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sprites/statue");
    let path = args.first().map_or(statue, std::path::PathBuf::from);
    if !path.is_dir() {
        eprintln!("morph_min: {} is no asset folder; usage: morph_min [ASSET [layers|bare [REPS]]]", path.display());
        return;
    }
    let asset = SpriteAsset::load(&path).unwrap_or_else(|e| {
        eprintln!("morph_min: {e}");
        std::process::exit(1)
    });
    if !asset.has_depth || asset.view_count() < 5 {
        eprintln!("morph_min: {} needs depth layers and at least 5 views", path.display());
        std::process::exit(1);
    }
    let layers = args.get(1).is_none_or(|s| s != "bare");
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(40).max(1);
    let p = MorphParams { layers, ..MorphParams::default() };
    for level in 0..3 {
        let mut times: Vec<f64> = (0..reps)
            .map(|i| {
                let frac = 0.3 + 0.01 * (i % 5) as f32;
                let t = Instant::now();
                let v = morph::warp_between(&asset, Between { k0: 3, k1: 4, frac }, level, &p);
                std::hint::black_box(if layers { v } else { morph::packed_only(v) });
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        println!("level {level} min {:.3} ms median {:.3}", times[0], times[reps / 2]);
    }
}

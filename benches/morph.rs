//! Cost of the view morph (SPEC §5) per sprite, at the mip levels the frame picks.
//!
//! The column asset (16 views, 256×640 at level 0): `assets/sprites/column` when it is there,
//! else baked into a temporary folder. Groups: `morph/level` (the depth-based morph at each
//! level, halfway between two views), `morph/fraction` (level 0 at several fractions), and
//! `morph/other` (cross-dissolve and the nearest view at level 0, for scale).
//!
//! `cargo bench --bench morph`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use spritewalk::asset::SpriteAsset;
use spritewalk::bake::{bake_asset, Object};
use spritewalk::morph::{self, Between, MorphParams};
use std::hint::black_box;
use std::path::PathBuf;

fn column() -> SpriteAsset {
    let committed = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sprites/column");
    if let Ok(a) = SpriteAsset::load(&committed) {
        if a.size() == (256, 640) && a.has_depth {
            return a;
        }
    }
    let dir = std::env::temp_dir().join(format!("spritewalk-morph-bench-{}", std::process::id()));
    bake_asset(Object::Column, &dir, 16, 256).expect("bake the column");
    let a = SpriteAsset::load(&dir).expect("load the baked column");
    let _ = std::fs::remove_dir_all(&dir);
    a
}

fn bench(c: &mut Criterion) {
    let asset = column();
    let p = MorphParams::default();
    let step = std::f64::consts::TAU / asset.view_count() as f64;
    let mut g = c.benchmark_group("morph/level");
    for level in 0..5 {
        let v = &asset.views[3][level];
        let id = BenchmarkId::from_parameter(format!("{level} ({}x{})", v.width, v.height));
        g.bench_with_input(id, &level, |b, &level| {
            b.iter(|| morph::warp_between(&asset, black_box(Between { k0: 3, k1: 4, frac: 0.5 }), level, &p))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("morph/fraction");
    for frac in [0.1f32, 0.25, 0.5] {
        g.bench_with_input(BenchmarkId::from_parameter(frac), &frac, |b, &frac| {
            b.iter(|| morph::warp_between(&asset, black_box(Between { k0: 3, k1: 4, frac }), 0, &p))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("morph/other");
    g.bench_function("select halfway, level 0", |b| {
        b.iter(|| morph::select(&asset, black_box(3.5 * step), 0, f64::INFINITY, true).into_owned())
    });
    g.bench_function("cross-dissolve, level 0", |b| {
        b.iter(|| morph::cross_dissolve(&asset.views[3][0], &asset.views[4][0], black_box(0.5)))
    });
    g.bench_function("nearest (borrowed), level 0", |b| {
        b.iter(|| morph::select(&asset, black_box(3.0 * step), 0, f64::INFINITY, true).width)
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

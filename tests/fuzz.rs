//! Hostile files (issue 7): the loaders fuzzed with proptest, a corpus of inputs replayed, and
//! resource bounds checked before memory is allocated.
//!
//! Every input goes through `scene::load` (which loads the scene's sprite assets, panorama and
//! ground too) inside `catch_unwind`: it must return `Ok` or `Err`, never panic. A scene that
//! loads is rendered (at 32×24) and must give an opaque frame. Inputs are arbitrary bytes and,
//! to get past the parsers' first checks, valid files mutated: bytes flipped, inserted, deleted,
//! truncated, tokens that matter to TOML and to the checks spliced in, PNG header fields
//! rewritten and chunk CRCs fixed up so that the decoder goes on to the pixel data.
//!
//! `tests/data/fuzz/` keeps inputs that once broke something, and hand-made nasty ones; each
//! is replayed by `corpus_replays_without_panics` (name prefix = which file it replaces).
//! Seeds are fixed; `STABILITY_SEED=random` and `STABILITY_CASES=N` explore further.

mod common;

use common::{crc32, temp_dir, write_sprite};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use spritewalk::camera::Camera;
use spritewalk::frame::Renderer;
use spritewalk::scene;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn config(cases: u32) -> ProptestConfig {
    let rng_seed = match std::env::var("STABILITY_SEED") {
        Ok(s) if s == "random" => RngSeed::Random,
        Ok(s) => RngSeed::Fixed(s.parse().expect("STABILITY_SEED is `random` or a number")),
        Err(_) => RngSeed::Fixed(0xf022_5eed),
    };
    let cases = std::env::var("STABILITY_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(cases);
    ProptestConfig { cases, rng_seed, failure_persistence: None, max_shrink_iters: 256, ..ProptestConfig::default() }
}

// ---------------------------------------------------------------------------------------------
// A valid scene on disk, to mutate.

const SCENE: &str = r#"# every table and key a scene may have
[camera]
position = [0.0, 5.0]
eye_height = 1.6
yaw_deg = 10.0
hfov_deg = 70.0

[output]
width = 64
height = 48

[panorama]
image = "pano.png"
horizon = 0.5
vfov_deg = 90.0

[ground]
image = "ground.png"
tile = 4.0

[shading]
mode = "cylinder"
ambient = 0.15

[[light]]
position = [4.0, 3.0, 2.0]
intensity = 0.8
color = [1.0, 0.9, 0.8]
falloff = "inverse_square"

[[light]]
position = [0.0, 2.0, 0.0]
intensity = 1.0

[[sprite]]
asset = "sprite"
position = [0.0, 0.0]
yaw_deg = 30.0
scale = 1.2

[[grove]]
asset = "sprite"
count = 20
area = [-5.0, -5.0, 5.0, 5.0]
seed = 7
scale = [0.8, 1.2]
"#;

/// A directory holding a valid scene, its sprite (2 views with normal and depth layers), a
/// ground and a panorama PNG of other pixel formats (grey 8-bit, RGB 16-bit).
struct Site {
    dir: PathBuf,
}

impl Site {
    fn new(name: &str) -> Site {
        let dir = temp_dir(&format!("fuzz-{name}"));
        write_sprite(&dir.join("sprite"), 8, 16, 2, true);
        image::GrayImage::from_fn(8, 8, |x, y| image::Luma([(x * 30 + y * 3) as u8]))
            .save(dir.join("ground.png"))
            .unwrap();
        image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(16, 8, |x, y| {
            image::Rgb([(x * 4000) as u16, (y * 8000) as u16, 30000])
        })
        .save(dir.join("pano.png"))
        .unwrap();
        std::fs::write(dir.join("scene.toml"), SCENE).unwrap();
        let site = Site { dir };
        site.load().expect("no panic").expect("the unmutated scene loads");
        site
    }

    fn scene(&self) -> PathBuf {
        self.dir.join("scene.toml")
    }

    /// The file a corpus or fuzz target replaces.
    fn target(&self, t: Target) -> PathBuf {
        self.dir.join(t.file())
    }

    /// Loads the scene; a panic becomes `Err(message)`. A scene that loads is rendered.
    fn load(&self) -> Result<Result<(), String>, String> {
        let path = self.scene();
        catch_unwind(AssertUnwindSafe(|| match scene::load(&path) {
            Ok(s) => {
                let camera = Camera::from_start(&s.camera);
                let pm = Renderer::new(&s).render(&s, &camera, 32, 24);
                assert!(pm.data().chunks_exact(4).all(|p| p[3] == 255), "a loaded scene rendered a non-opaque frame");
                Ok(())
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.is_empty() && e.exit_code() != 0);
                Err(msg)
            }
        }))
        .map_err(|p| {
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        })
    }

    /// Writes `bytes` as target `t`, loads, restores the original; a panic fails the case,
    /// saving the input next to the temp dir and naming it.
    fn check(&self, t: Target, bytes: &[u8]) -> Result<Result<(), String>, TestCaseError> {
        let path = self.target(t);
        let original = std::fs::read(&path).unwrap();
        std::fs::write(&path, bytes).unwrap();
        let out = self.load();
        std::fs::write(&path, original).unwrap();
        match out {
            Ok(r) => Ok(r),
            Err(panic) => {
                let keep = self.dir.with_extension(format!("failure-{}", t.file().replace('/', "-")));
                std::fs::write(&keep, bytes).unwrap();
                Err(TestCaseError::fail(format!(
                    "loading a mutated {} panicked: {panic}\ninput kept in {} ({} bytes): {:?}",
                    t.file(),
                    keep.display(),
                    bytes.len(),
                    String::from_utf8_lossy(&bytes[..bytes.len().min(600)])
                )))
            }
        }
    }
}

/// Which file of the site an input replaces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    Scene,
    SpriteToml,
    Albedo,
    Normal,
    Depth,
    Ground,
    Panorama,
}

impl Target {
    const PNGS: [Target; 5] = [Target::Albedo, Target::Normal, Target::Depth, Target::Ground, Target::Panorama];

    fn file(self) -> &'static str {
        match self {
            Target::Scene => "scene.toml",
            Target::SpriteToml => "sprite/sprite.toml",
            Target::Albedo => "sprite/albedo_00.png",
            Target::Normal => "sprite/normal_01.png",
            Target::Depth => "sprite/depth_00.png",
            Target::Ground => "ground.png",
            Target::Panorama => "pano.png",
        }
    }

    /// The corpus file-name prefix of a target.
    fn prefix(self) -> &'static str {
        match self {
            Target::Scene => "scene",
            Target::SpriteToml => "sprite",
            Target::Albedo => "albedo",
            Target::Normal => "normal",
            Target::Depth => "depth",
            Target::Ground => "ground",
            Target::Panorama => "pano",
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Mutations.

/// Tokens that matter to TOML, to the checks and to file patterns.
const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "+inf",
    "1e309",
    "-1e309",
    "0",
    "-0.0",
    "-1",
    "1e9",
    "1e10",
    "1e-300",
    "18446744073709551615",
    "9223372036854775807",
    "-9223372036854775808",
    "0x7f",
    "\"",
    "'",
    "\"\"\"",
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "{ a = 1 }",
    "=",
    ",",
    ".",
    "\n",
    "\r\n",
    "\r",
    "\t",
    "#",
    "\\",
    "\\u0000",
    "\\uD800",
    "é",
    "\u{feff}",
    "🙂",
    "\u{0}",
    "\u{301}",
    "../",
    "/",
    "sprite/../sprite",
    "true",
    "1979-05-27T07:32:00Z",
    "[camera]",
    "[output]",
    "[shading]",
    "[[sprite]]\nasset = \"sprite\"\nposition = [0.0, 0.0]\n",
    "[[light]]\nposition = [1.0, 0.0, 0.0]\nintensity = 1e9\nfalloff = \"inverse_square\"\n",
    "[[grove]]\nasset = \"sprite\"\ncount = 50\narea = [0.0, 0.0, 0.0, 0.0]\n",
    "width = 16384",
    "height = 1",
    "mode = \"cylinder-literal\"",
    "mode = \"normalmap\"",
    "mode = \"unshaded\"",
    "tile = 0.001",
    "count = 200000",
    "scale = [1e-6, 1e6]",
    "hfov_deg = 179.0",
    "hfov_deg = 1.0",
    "eye_height = 0.001",
    "position = [1e9, -1e9]",
    "radius = 1e-300",
    "height = 999999.0",
    "views = 1024",
    "views = 1",
    "views = 0",
    "map_resolution = 65536",
    "map_resolution = 1",
    "depth_range = [0.0, 0.0]",
    "depth_range = [-1e308, 1e308]",
    "albedo = \"albedo_{k:0999}.png\"",
    "{k:016}",
    "{k:x}",
    "{k",
    "{k}",
    "{k:02}",
    "normal = \"normal_{k:02}.png\"",
    "depth = \"depth_{k:02}.png\"",
];

#[derive(Clone, Debug)]
enum Op {
    Flip {
        at: usize,
        bit: u8,
    },
    Set {
        at: usize,
        byte: u8,
    },
    Insert {
        at: usize,
        bytes: Vec<u8>,
    },
    Token {
        at: usize,
        token: &'static str,
        replace: usize,
    },
    Delete {
        at: usize,
        len: usize,
    },
    Duplicate {
        at: usize,
        len: usize,
        to: usize,
    },
    Truncate {
        at: usize,
    },
    /// Replaces the `n`-th number literal (mod their count) with a token: keeps the TOML valid
    /// more often, so that the range checks and the renderer see extreme values.
    Number {
        n: usize,
        token: &'static str,
    },
}

/// Values for `Op::Number`: bounds, just past them, and extremes.
const NUMBERS: &[&str] = &[
    "0",
    "-0.0",
    "1",
    "-1",
    "0.001",
    "1e-3",
    "0.00099",
    "1e-6",
    "1e-7",
    "1e-300",
    "5e-324",
    "1e6",
    "-1e6",
    "1e9",
    "-1e9",
    "1.0000001e9",
    "1e10",
    "1e308",
    "-1e308",
    "1.0",
    "179.0",
    "179.0001",
    "0.999",
    "1000.0",
    "1000.1",
    "16384",
    "16385",
    "1024",
    "1025",
    "65536",
    "2000000",
    "2000001",
    "nan",
    "inf",
    "-inf",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "0.5",
    "3",
];

/// A byte, mostly printable ASCII (else most texts stop at the UTF-8 check).
fn byte() -> impl Strategy<Value = u8> {
    prop_oneof![4 => 0x20..0x7fu8, 1 => Just(b'\n'), 1 => any::<u8>()]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => (any::<usize>(), prop_oneof![6 => 0..7u8, 1 => Just(7u8)]).prop_map(|(at, bit)| Op::Flip { at, bit }),
        2 => (any::<usize>(), byte()).prop_map(|(at, byte)| Op::Set { at, byte }),
        1 => (any::<usize>(), prop::collection::vec(byte(), 1..8)).prop_map(|(at, bytes)| Op::Insert { at, bytes }),
        4 => (any::<usize>(), prop::sample::select(TOKENS), 0..12usize).prop_map(|(at, token, replace)| Op::Token { at, token, replace }),
        2 => (any::<usize>(), 1..40usize).prop_map(|(at, len)| Op::Delete { at, len }),
        1 => (any::<usize>(), 1..200usize, any::<usize>()).prop_map(|(at, len, to)| Op::Duplicate { at, len, to }),
        1 => any::<usize>().prop_map(|at| Op::Truncate { at }),
        6 => (any::<usize>(), prop::sample::select(NUMBERS)).prop_map(|(n, token)| Op::Number { n, token }),
    ]
}

/// Byte ranges of the number literals of a TOML text (a digit or a sign and what follows).
fn numbers(data: &[u8]) -> Vec<std::ops::Range<usize>> {
    let num = |b: u8| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'+' | b'-' | b'_');
    let mut out = Vec::new();
    let mut i = 0;
    while i < data.len() {
        let starts = data[i].is_ascii_digit()
            || (matches!(data[i], b'-' | b'+') && data.get(i + 1).is_some_and(u8::is_ascii_digit));
        if starts && (i == 0 || !data[i - 1].is_ascii_alphanumeric() && data[i - 1] != b'_') {
            let start = i;
            while i < data.len() && num(data[i]) {
                i += 1;
            }
            out.push(start..i);
        } else {
            i += 1;
        }
    }
    out
}

fn apply(data: &mut Vec<u8>, op: &Op) {
    let n = data.len();
    let pos = |at: usize| if n == 0 { 0 } else { at % (n + 1) };
    match op {
        Op::Flip { at, bit } if n > 0 => data[at % n] ^= 1 << bit,
        Op::Set { at, byte } if n > 0 => data[at % n] = *byte,
        Op::Flip { .. } | Op::Set { .. } => {}
        Op::Insert { at, bytes } => {
            let p = pos(*at);
            data.splice(p..p, bytes.iter().copied());
        }
        Op::Token { at, token, replace } => {
            let p = pos(*at);
            let end = (p + replace).min(n);
            data.splice(p..end, token.bytes());
        }
        Op::Delete { at, len } => {
            let p = pos(*at);
            data.drain(p..(p + len).min(n));
        }
        Op::Duplicate { at, len, to } => {
            let p = pos(*at);
            let chunk: Vec<u8> = data[p..(p + len).min(n)].to_vec();
            let q = pos(*to);
            data.splice(q..q, chunk);
        }
        Op::Truncate { at } => data.truncate(pos(*at)),
        Op::Number { n, token } => {
            let ns = numbers(data);
            if !ns.is_empty() {
                data.splice(ns[n % ns.len()].clone(), token.bytes());
            }
        }
    }
}

/// PNG-aware mutations: header fields rewritten, chunks dropped or repeated.
#[derive(Clone, Debug)]
enum PngOp {
    Bytes(Op),
    /// IHDR field: 0 width, 1 height, 2 bit depth, 3 colour type, 4 compression, 5 filter,
    /// 6 interlace.
    Ihdr {
        field: u8,
        value: u32,
    },
    /// Drops chunk `i` (mod the chunk count).
    DropChunk(usize),
    /// Repeats chunk `i` after itself.
    RepeatChunk(usize),
}

fn dimension() -> impl Strategy<Value = u32> {
    prop_oneof![
        Just(0u32),
        Just(1),
        Just(2),
        Just(8192),
        Just(8193),
        Just(100_000),
        Just(u32::MAX),
        Just(1 << 31),
        any::<u32>()
    ]
}

fn png_op() -> impl Strategy<Value = PngOp> {
    prop_oneof![
        4 => op().prop_map(PngOp::Bytes),
        2 => (0..2u8, dimension()).prop_map(|(field, value)| PngOp::Ihdr { field, value }),
        2 => (2..7u8, prop_oneof![Just(0u32), Just(1), Just(2), Just(3), Just(4), Just(6), Just(8), Just(16), 0..256u32])
            .prop_map(|(field, value)| PngOp::Ihdr { field, value }),
        1 => any::<usize>().prop_map(PngOp::DropChunk),
        1 => any::<usize>().prop_map(PngOp::RepeatChunk),
    ]
}

/// Byte ranges of the chunks (length, type, data, CRC) that are complete.
fn chunks(data: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 12 <= data.len() {
        let len = u32::from_be_bytes(data[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = at.checked_add(12).and_then(|e| e.checked_add(len)).filter(|&e| e <= data.len()) else { break };
        out.push(at..end);
        at = end;
    }
    out
}

/// Recomputes the CRC of every complete chunk, so that mutations reach the decoder proper.
fn fix_crcs(data: &mut [u8]) {
    for c in chunks(data) {
        let crc = crc32(&data[c.start + 4..c.end - 4]);
        data[c.end - 4..c.end].copy_from_slice(&crc.to_be_bytes());
    }
}

fn apply_png(data: &mut Vec<u8>, op: &PngOp) {
    match op {
        PngOp::Bytes(o) => apply(data, o),
        PngOp::Ihdr { field, value } => {
            // IHDR's data starts at byte 16: width (4), height (4), then five one-byte fields.
            let (at, bytes) = match field {
                0 => (16, value.to_be_bytes().to_vec()),
                1 => (20, value.to_be_bytes().to_vec()),
                f => (22 + *f as usize, vec![*value as u8]),
            };
            if data.len() >= at + bytes.len() {
                data[at..at + bytes.len()].copy_from_slice(&bytes);
            }
        }
        PngOp::DropChunk(i) => {
            let cs = chunks(data);
            if !cs.is_empty() {
                data.drain(cs[i % cs.len()].clone());
            }
        }
        PngOp::RepeatChunk(i) => {
            let cs = chunks(data);
            if !cs.is_empty() {
                let c = cs[i % cs.len()].clone();
                let chunk = data[c.clone()].to_vec();
                data.splice(c.end..c.end, chunk);
            }
        }
    }
}

const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

/// A PNG of a signature and the given chunks (type, data), CRCs right.
fn png_of(chunks: &[(&[u8; 4], Vec<u8>)]) -> Vec<u8> {
    let mut b = SIGNATURE.to_vec();
    for (ty, data) in chunks {
        b.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let start = b.len();
        b.extend_from_slice(*ty);
        b.extend_from_slice(data);
        let crc = crc32(&b[start..]);
        b.extend_from_slice(&crc.to_be_bytes());
    }
    b
}

/// An IHDR chunk's data.
fn ihdr(w: u32, h: u32, depth: u8, colour: u8) -> Vec<u8> {
    let mut d = w.to_be_bytes().to_vec();
    d.extend_from_slice(&h.to_be_bytes());
    d.extend_from_slice(&[depth, colour, 0, 0, 0]);
    d
}

// ---------------------------------------------------------------------------------------------
// Properties.

proptest! {
    #![proptest_config(config(2000))]

    /// Arbitrary bytes as the scene file: an error, never a panic.
    #[test]
    fn arbitrary_bytes_as_a_scene_are_an_error(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        static SITE: OnceLock<Site> = OnceLock::new();
        let s = SITE.get_or_init(|| Site::new("scene-bytes"));
        let r = s.check(Target::Scene, &bytes)?;
        prop_assert!(r.is_err(), "random bytes loaded as a scene");
    }

    /// The valid scene mutated: loads or gives an error, never panics; what loads renders.
    #[test]
    fn mutated_scenes_never_panic(ops in prop::collection::vec(op(), 1..4)) {
        static SITE: OnceLock<Site> = OnceLock::new();
        let s = SITE.get_or_init(|| Site::new("scene-mutated"));
        let mut text = SCENE.as_bytes().to_vec();
        for o in &ops {
            apply(&mut text, o);
        }
        let _loaded_or_refused = s.check(Target::Scene, &text)?;
    }

    /// The sprite's `sprite.toml` mutated, or arbitrary bytes: never a panic.
    #[test]
    fn mutated_sprite_files_never_panic(
        ops in prop::collection::vec(op(), 1..4),
        random in prop::option::weighted(0.2, prop::collection::vec(any::<u8>(), 0..1024)),
    ) {
        static SITE: OnceLock<Site> = OnceLock::new();
        let s = SITE.get_or_init(|| Site::new("sprite-mutated"));
        let mut text = std::fs::read(s.target(Target::SpriteToml)).unwrap();
        for o in &ops {
            apply(&mut text, o);
        }
        let _loaded_or_refused = s.check(Target::SpriteToml, random.as_deref().unwrap_or(&text))?;
    }

    /// A view, a normal or depth layer, the ground or the panorama: a valid PNG mutated (header
    /// fields rewritten, chunks dropped or repeated, bytes changed; CRCs fixed up or not),
    /// truncated, or arbitrary bytes behind a PNG signature: never a panic.
    #[test]
    fn mutated_pngs_never_panic(
        target in prop::sample::select(Target::PNGS.to_vec()),
        ops in prop::collection::vec(png_op(), 1..6),
        fix in prop::bool::weighted(0.7),
        random in prop::option::weighted(0.15, prop::collection::vec(any::<u8>(), 0..2048)),
    ) {
        static SITE: OnceLock<Site> = OnceLock::new();
        let s = SITE.get_or_init(|| Site::new("png-mutated"));
        let mut data = match random {
            Some(r) => SIGNATURE.iter().copied().chain(r).collect(),
            None => std::fs::read(s.target(target)).unwrap(),
        };
        for o in &ops {
            apply_png(&mut data, o);
        }
        if fix {
            fix_crcs(&mut data);
        }
        let _loaded_or_refused = s.check(target, &data)?;
    }
}

proptest! {
    #![proptest_config(config(300))]

    /// Valid PNGs of every pixel format the PNG encoder writes (grey, grey+alpha, RGB, RGBA; 8
    /// and 16 bits), degenerate sizes (1×1, one row or column up to 8192 long) and coverage
    /// (all transparent, all opaque, random) as the ground, the panorama or a one-view sprite's
    /// albedo: they load, and the scene renders an opaque frame.
    #[test]
    fn degenerate_valid_pngs_load_and_render(
        target in prop::sample::select(vec![Target::Ground, Target::Panorama, Target::Albedo]),
        format in 0..8u8,
        size in prop_oneof![
            Just((1u32, 1u32)), Just((1, 300)), Just((300, 1)), Just((2, 2)), Just((8192, 1)), Just((1, 8192)),
            (1..40u32, 1..40u32),
        ],
        alpha in prop_oneof![Just(Some(0u8)), Just(Some(255u8)), Just(None)],
        seed in any::<u64>(),
    ) {
        static SITE: OnceLock<Site> = OnceLock::new();
        let s = SITE.get_or_init(|| Site::new("png-valid"));
        let png = weird_png(format, size, alpha, seed);
        let sprite_toml = s.target(Target::SpriteToml);
        let original = std::fs::read(&sprite_toml).unwrap();
        if target == Target::Albedo {
            // One view without layers: the view's size is free.
            std::fs::write(&sprite_toml, "radius = 0.5\nheight = 2.0\nviews = 1\nalbedo = \"albedo_{k:02}.png\"\n").unwrap();
        }
        let r = s.check(target, &png);
        std::fs::write(&sprite_toml, original).unwrap();
        let r = r?;
        prop_assert!(r.is_ok(), "a valid {}x{} PNG (format {}) as {} was refused: {:?}", size.0, size.1, format, target.file(), r);
    }
}

/// A PNG of `size` in pixel format `format` (0..8: L8, La8, Rgb8, Rgba8, L16, La16, Rgb16,
/// Rgba16), pseudo-random colours, alpha all `a` or random.
fn weird_png(format: u8, (w, h): (u32, u32), alpha: Option<u8>, seed: u64) -> Vec<u8> {
    let mut rng = spritewalk::scene::SplitMix64(seed);
    let base = image::RgbaImage::from_fn(w, h, |_, _| {
        let v = rng.next_u64().to_le_bytes();
        image::Rgba([v[0], v[1], v[2], alpha.unwrap_or(v[3])])
    });
    let img = image::DynamicImage::ImageRgba8(base);
    let img = match format {
        0 => image::DynamicImage::ImageLuma8(img.to_luma8()),
        1 => image::DynamicImage::ImageLumaA8(img.to_luma_alpha8()),
        2 => image::DynamicImage::ImageRgb8(img.to_rgb8()),
        3 => img,
        4 => image::DynamicImage::ImageLuma16(img.to_luma16()),
        5 => image::DynamicImage::ImageLumaA16(img.to_luma_alpha16()),
        6 => image::DynamicImage::ImageRgb16(img.to_rgb16()),
        _ => image::DynamicImage::ImageRgba16(img.to_rgba16()),
    };
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

// ---------------------------------------------------------------------------------------------
// The corpus.

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz")
}

/// Every file of `tests/data/fuzz/` replaces the file its name's prefix names (`scene-`,
/// `sprite-`, `albedo-`, `normal-`, `depth-`, `ground-`, `pano-`): none may panic. Files whose
/// name has `.err.` must give an error; `.ok.` must load.
#[test]
fn corpus_replays_without_panics() {
    let s = Site::new("corpus");
    let mut n = 0;
    let mut entries: Vec<_> = std::fs::read_dir(corpus_dir()).unwrap().map(|e| e.unwrap().path()).collect();
    entries.sort();
    for path in entries {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name == "README.md" {
            continue;
        }
        let targets = [
            Target::Scene,
            Target::SpriteToml,
            Target::Albedo,
            Target::Normal,
            Target::Depth,
            Target::Ground,
            Target::Panorama,
        ];
        let t = targets
            .into_iter()
            .find(|t| name.starts_with(&format!("{}-", t.prefix())))
            .unwrap_or_else(|| panic!("{name}: the name must start with which file it replaces"));
        let bytes = std::fs::read(&path).unwrap();
        match s.check(t, &bytes) {
            Err(e) => panic!("{name}: {e}"),
            Ok(r) => {
                if name.contains(".err.") {
                    assert!(r.is_err(), "{name}: expected an error");
                }
                if name.contains(".ok.") {
                    assert!(r.is_ok(), "{name}: expected to load: {r:?}");
                }
            }
        }
        n += 1;
    }
    assert!(n >= 10, "the corpus has only {n} inputs");
}

/// Writes the hand-made corpus entries that are easier to make in code than by hand
/// (`STABILITY_WRITE_CORPUS=1 cargo test --release --test fuzz write_corpus`).
#[test]
fn write_corpus() {
    if std::env::var("STABILITY_WRITE_CORPUS").is_err() {
        return;
    }
    let d = corpus_dir();
    std::fs::create_dir_all(&d).unwrap();
    let w = |name: &str, b: &[u8]| std::fs::write(d.join(name), b).unwrap();
    w("albedo-huge-header-100000x100000.err.png", &png_of(&[(b"IHDR", ihdr(100_000, 100_000, 8, 6))]));
    w("albedo-zero-width.err.png", &png_of(&[(b"IHDR", ihdr(0, 16, 8, 6)), (b"IEND", vec![])]));
    w("albedo-signature-only.err.png", &SIGNATURE);
    w("albedo-max-side-header-only.err.png", &png_of(&[(b"IHDR", ihdr(8192, 8192, 16, 6)), (b"IEND", vec![])]));
    w("ground-u32-max-header.err.png", &png_of(&[(b"IHDR", ihdr(u32::MAX, u32::MAX, 8, 2))]));
    w("pano-palette-without-plte.err.png", &png_of(&[(b"IHDR", ihdr(4, 4, 8, 3)), (b"IEND", vec![])]));
    w("depth-bad-bit-depth.err.png", &png_of(&[(b"IHDR", ihdr(8, 16, 7, 0)), (b"IEND", vec![])]));
    // The real albedo with its IDAT cut in half (CRC fixed) and with a wrong CRC.
    let s = Site::new("corpus-writer");
    let albedo = std::fs::read(s.target(Target::Albedo)).unwrap();
    let idat = chunks(&albedo).into_iter().find(|c| &albedo[c.start + 4..c.start + 8] == b"IDAT").unwrap();
    let mut cut = albedo[..idat.start].to_vec();
    let half = (idat.len() - 12) / 2;
    cut.extend_from_slice(&(half as u32).to_be_bytes());
    cut.extend_from_slice(&albedo[idat.start + 4..idat.start + 8 + half]);
    cut.extend_from_slice(&[0; 4]);
    fix_crcs(&mut cut);
    w("albedo-idat-cut-in-half.err.png", &cut);
    let mut bad_crc = albedo.clone();
    let last = bad_crc.len() - 1;
    bad_crc[last] ^= 0xff;
    w("albedo-bad-iend-crc.png", &bad_crc);
    w("albedo-gif-signature.err.png", b"GIF89a\x01\x00\x01\x00not a png");
}

// ---------------------------------------------------------------------------------------------
// Resource bounds, library level (tests/cli.rs covers a huge albedo header, a billion-sprite
// grove and a million views through the binary).

fn write(s: &Site, t: Target, text: &str) {
    std::fs::write(s.target(t), text).unwrap();
}

/// The sprite's total texels are bounded from view 0's header, before any view is decoded: a
/// PNG claiming 4096×4096 (with no pixel data to speak of) for 8 views is refused by the texel
/// bound, not by the decoder (which would have allocated the view first).
#[test]
fn sprite_texels_are_bounded_before_decoding() {
    let s = Site::new("texels");
    let toml = std::fs::read_to_string(s.target(Target::SpriteToml)).unwrap().replace("views = 2", "views = 8");
    write(&s, Target::SpriteToml, &toml);
    // A header and the start of pixel data (the decoder would allocate 4096×4096 for it).
    let png = png_of(&[(b"IHDR", ihdr(4096, 4096, 8, 6)), (b"IDAT", vec![0x78, 0x9c, 0x63]), (b"IEND", vec![])]);
    std::fs::write(s.target(Target::Albedo), png).unwrap();
    let e = s.load().expect("no panic").expect_err("refused");
    assert!(e.contains("albedo_00.png") && e.contains("4096x4096") && e.contains("texels"), "{e}");
}

/// A panorama or ground whose header claims 100000×100000 is refused, naming the file.
#[test]
fn huge_panorama_and_ground_headers_are_refused() {
    let s = Site::new("huge-bg");
    for t in [Target::Panorama, Target::Ground] {
        let e = s.check(t, &png_of(&[(b"IHDR", ihdr(100_000, 100_000, 8, 2))])).unwrap().expect_err("refused");
        assert!(e.contains(t.file()) && e.contains("8192"), "{e}");
    }
}

/// More lights than `MAX_LIGHTS`, and groves that together pass `MAX_SPRITES` although each
/// alone would not, are refused with the bound named.
#[test]
fn light_and_sprite_counts_are_bounded() {
    let s = Site::new("counts");
    let light = "[[light]]\nposition = [0.0, 3.0, 0.0]\nintensity = 1.0\n";
    write(&s, Target::Scene, &format!("[camera]\nposition = [0.0, 5.0]\n{}", light.repeat(scene::MAX_LIGHTS + 1)));
    let e = s.load().unwrap().expect_err("refused");
    assert!(e.contains(&format!("at most {}", scene::MAX_LIGHTS)), "{e}");
    write(&s, Target::Scene, &format!("[camera]\nposition = [0.0, 5.0]\n{}", light.repeat(scene::MAX_LIGHTS)));
    s.load().unwrap().expect("MAX_LIGHTS lights load");
    let half = scene::MAX_SPRITES / 2 + 1;
    let grove = format!("[[grove]]\nasset = \"sprite\"\ncount = {half}\narea = [0.0, 0.0, 1.0, 1.0]\n");
    write(&s, Target::Scene, &format!("[camera]\nposition = [0.0, 5.0]\n{grove}{grove}"));
    let e = s.load().unwrap().expect_err("refused");
    assert!(e.contains("[[grove]] #2") && e.contains(&scene::MAX_SPRITES.to_string()), "{e}");
}

/// An output size past `MAX_OUTPUT_SIDE` is refused (the frame would be allocated from it).
#[test]
fn output_size_is_bounded() {
    let s = Site::new("output");
    for (w, h) in [(scene::MAX_OUTPUT_SIDE + 1, 10), (10, scene::MAX_OUTPUT_SIDE + 1), (0, 10)] {
        write(&s, Target::Scene, &format!("[camera]\nposition = [0.0, 5.0]\n[output]\nwidth = {w}\nheight = {h}\n"));
        let e = s.load().unwrap().expect_err("refused");
        assert!(e.contains("[output]") && e.contains(&scene::MAX_OUTPUT_SIDE.to_string()), "{e}");
    }
}

/// Regression: toml's deserializer left the elements past N of a `[f64; N]` unread, so
/// `position = [1.0, 2.0, 3.0]` for an (x, z) pair loaded as [1.0, 2.0]. Every fixed-length
/// array is now refused at any other length, naming the line.
#[test]
fn arrays_of_the_wrong_length_are_refused() {
    let s = Site::new("arity");
    let cam = "[camera]\nposition = [0.0, 5.0]\n";
    for (text, line) in [
        ("[camera]\nposition = [0.0, 5.0, 1.0]\n".to_string(), 2),
        ("[camera]\nposition = [0.0]\n".to_string(), 2),
        (format!("{cam}[ground]\ncolor = [0.1, 0.2, 0.3, 0.4]\n"), 4),
        (format!("{cam}[[light]]\nposition = [1.0, 2.0]\nintensity = 1.0\n"), 4),
        (format!("{cam}[[light]]\nposition = [1.0, 2.0, 3.0]\nintensity = 1.0\ncolor = [1.0, 1.0]\n"), 6),
        (format!("{cam}[[sprite]]\nasset = \"sprite\"\nposition = [1.0, 2.0, 3.0]\n"), 5),
        (format!("{cam}[[grove]]\nasset = \"sprite\"\ncount = 1\narea = [0.0, 0.0, 1.0, 1.0, 2.0]\n"), 6),
        (
            format!(
                "{cam}[[grove]]\nasset = \"sprite\"\ncount = 1\narea = [0.0, 0.0, 1.0, 1.0]\nscale = [1.0, 1.0, 1.0]\n"
            ),
            7,
        ),
    ] {
        write(&s, Target::Scene, &text);
        let e = s.load().unwrap().expect_err(&text);
        assert!(e.contains(&format!("scene.toml:{line}:")) && e.contains("numbers"), "{text}\n→ {e}");
    }
    write(&s, Target::Scene, SCENE);
    let toml = std::fs::read_to_string(s.target(Target::SpriteToml)).unwrap();
    let bad = toml.replace("depth_range = [-0.5, 0.5]", "depth_range = [-0.5, 0.5, 1.0]");
    assert_ne!(toml, bad);
    let e = s.check(Target::SpriteToml, bad.as_bytes()).unwrap().expect_err("refused");
    assert!(e.contains("sprite.toml:") && e.contains("numbers"), "{e}");
}

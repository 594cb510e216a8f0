//! Helpers shared by the integration tests: synthetic sprite assets and scenes on disk.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A fresh, empty temporary directory for one test (removed first if it exists).
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spritewalk-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes a synthetic sprite asset: `views` views of `w`×`h`, each an opaque rounded column
/// whose colour depends on the view index (so views can be told apart), with a transparent
/// margin at the top; optional normal and depth layers of a cylinder.
pub fn write_sprite(dir: &Path, w: u32, h: u32, views: usize, layers: bool) {
    std::fs::create_dir_all(dir).unwrap();
    let mut toml = format!("radius = 0.5\nheight = 2.0\nviews = {views}\nalbedo = \"albedo_{{k:02}}.png\"\n");
    if layers {
        toml += "normal = \"normal_{k:02}.png\"\ndepth = \"depth_{k:02}.png\"\ndepth_range = [-0.5, 0.5]\n";
    }
    std::fs::write(dir.join("sprite.toml"), toml).unwrap();
    for k in 0..views {
        let mut a = image::RgbaImage::new(w, h);
        let mut n = image::RgbaImage::new(w, h);
        let mut d = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let s = (x as f32 + 0.5) / w as f32 * 2.0 - 1.0;
                let inside = s.abs() < 0.8 && y >= h / 8;
                if !inside {
                    continue;
                }
                let c = (k * 40 % 200) as u8;
                a.put_pixel(x, y, image::Rgba([200, 60 + c / 2, 40 + c, 255]));
                let nz = (1.0 - s * s).max(0.0).sqrt();
                n.put_pixel(
                    x,
                    y,
                    image::Rgba([((s * 0.5 + 0.5) * 255.0) as u8, 128, ((nz * 0.5 + 0.5) * 255.0) as u8, 255]),
                );
                d.put_pixel(x, y, image::Luma([((0.5 - nz * 0.5) * 65535.0) as u16]));
            }
        }
        a.save(dir.join(format!("albedo_{k:02}.png"))).unwrap();
        if layers {
            n.save(dir.join(format!("normal_{k:02}.png"))).unwrap();
            d.save(dir.join(format!("depth_{k:02}.png"))).unwrap();
        }
    }
}

/// A small scene text around a sprite folder `asset` (relative to the scene file).
pub fn scene_text(asset: &str, extra: &str) -> String {
    format!(
        "[camera]\nposition = [0.0, 6.0]\neye_height = 1.6\nyaw_deg = 0.0\nhfov_deg = 70.0\n\
         [output]\nwidth = 96\nheight = 64\n\
         [shading]\nmode = \"cylinder\"\nambient = 0.15\n\
         [[light]]\nposition = [4.0, 3.0, 2.0]\nintensity = 0.8\ncolor = [1.0, 0.9, 0.8]\n\
         [[sprite]]\nasset = \"{asset}\"\nposition = [0.0, 0.0]\n\
         [[sprite]]\nasset = \"{asset}\"\nposition = [1.5, -2.0]\nyaw_deg = 30.0\nscale = 1.2\n{extra}"
    )
}

/// Writes a scene with a synthetic sprite into `dir`; returns the scene path.
pub fn write_scene(dir: &Path, extra: &str) -> PathBuf {
    write_sprite(&dir.join("sprite"), 24, 48, 8, true);
    let p = dir.join("scene.toml");
    std::fs::write(&p, scene_text("sprite", extra)).unwrap();
    p
}

/// CRC-32 (ISO-HDLC, as PNG chunks use), for hand-made PNG bytes.
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

//! Drawing for the report: the error-against-time plot (tiny-skia) and 8×8 bitmap text
//! (font8x8 glyphs drawn as pixels).

use super::Summary;
use crate::error::{Error, Result};
use crate::shade::{Layers, Mode};
use font8x8::UnicodeFonts;
use std::path::Path;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, StrokeDash, Transform};

/// Draws `s` with its top-left corner at (x, y), each font pixel `scale`×`scale`.
pub fn text(pm: &mut Pixmap, x: i32, y: i32, s: &str, scale: u32, color: Color) {
    let mut paint = Paint::default();
    paint.set_color(color);
    paint.anti_alias = false;
    let sc = scale as i32;
    for (i, ch) in s.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS.get(ch).or_else(|| font8x8::LATIN_FONTS.get(ch)).unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    let px = x + (i as i32 * 8 + col) * sc;
                    let py = y + row as i32 * sc;
                    if let Some(r) = Rect::from_xywh(px as f32, py as f32, sc as f32, sc as f32) {
                        pm.fill_rect(r, &paint, Transform::identity(), None);
                    }
                }
            }
        }
    }
}

/// Width in pixels of `s` drawn at `scale`.
pub fn text_width(s: &str, scale: u32) -> i32 {
    (s.chars().count() * 8) as i32 * scale as i32
}

/// The colour of a mode's marker.
pub fn mode_color(mode: Mode) -> Color {
    let (r, g, b) = match mode {
        Mode::Unshaded => (120, 120, 120),
        Mode::Flat => (230, 159, 0),
        Mode::Cylinder => (213, 94, 0),
        Mode::CylinderLiteral => (204, 121, 167),
        Mode::NormalMap => (0, 0, 0),
        Mode::Silhouette => (86, 180, 233),
        Mode::Hull => (0, 114, 178),
        Mode::HullShadow => (0, 158, 115),
    };
    Color::from_rgba8(r, g, b, 255)
}

/// A marker of `mode`'s shape centred on (x, y), radius `r`.
pub fn marker(pm: &mut Pixmap, mode: Mode, x: f32, y: f32, r: f32) {
    let idx = Mode::ALL.iter().position(|&m| m == mode).unwrap_or(0);
    let mut pb = PathBuilder::new();
    let poly = |pb: &mut PathBuilder, n: usize, rot: f32, rr: &dyn Fn(usize) -> f32| {
        for i in 0..n {
            let a = rot + std::f32::consts::TAU * i as f32 / n as f32;
            let (px, py) = (x + rr(i) * a.cos(), y + rr(i) * a.sin());
            if i == 0 {
                pb.move_to(px, py);
            } else {
                pb.line_to(px, py);
            }
        }
        pb.close();
    };
    let up = -std::f32::consts::FRAC_PI_2;
    match idx {
        0 => pb.push_circle(x, y, r),
        1 => poly(&mut pb, 4, std::f32::consts::FRAC_PI_4, &|_| r * 1.2),
        2 => poly(&mut pb, 3, up, &|_| r * 1.3),
        3 => poly(&mut pb, 3, -up, &|_| r * 1.3),
        4 => poly(&mut pb, 4, 0.0, &|_| r * 1.3),
        5 => poly(&mut pb, 10, up, &|i| if i % 2 == 0 { r * 1.5 } else { r * 0.65 }),
        6 => poly(&mut pb, 6, 0.0, &|_| r * 1.15),
        _ => poly(&mut pb, 8, up, &|i| if i % 2 == 0 { r * 1.4 } else { r * 0.5 }),
    }
    let Some(path) = pb.finish() else { return };
    let mut paint = Paint::default();
    paint.set_color(mode_color(mode));
    paint.anti_alias = true;
    pm.fill_path(&path, &paint, FillRule::Winding, Transform::identity(), None);
    paint.set_color(Color::from_rgba8(255, 255, 255, 255));
    let stroke = Stroke { width: 1.0, ..Stroke::default() };
    pm.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
}

fn line(pm: &mut Pixmap, pts: &[(f32, f32)], color: Color, width: f32, dash: Option<Vec<f32>>) {
    let mut pb = PathBuilder::new();
    for (i, &(x, y)) in pts.iter().enumerate() {
        if i == 0 {
            pb.move_to(x, y);
        } else {
            pb.line_to(x, y);
        }
    }
    let Some(path) = pb.finish() else { return };
    let mut paint = Paint::default();
    paint.set_color(color);
    paint.anti_alias = true;
    let stroke = Stroke { width, dash: dash.and_then(|d| StrokeDash::new(d, 0.0)), ..Stroke::default() };
    pm.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
}

/// The points on the Pareto front of (time, error), both to be small: sorted by time, each
/// with an error below every faster point's.
pub fn pareto(points: &[(f64, f64)]) -> Vec<usize> {
    let mut idx: Vec<usize> =
        (0..points.len()).filter(|&i| points[i].0.is_finite() && points[i].1.is_finite()).collect();
    idx.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0).then(points[a].1.total_cmp(&points[b].1)));
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in idx {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

/// Log-axis ticks (1, 2, 5 × 10^k) within [lo, hi] (values, not logs).
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let mut e = lo.log10().floor() as i32 - 1;
    while 10f64.powi(e) <= hi * 10.0 {
        for m in [1.0, 2.0, 5.0] {
            let v = m * 10f64.powi(e);
            if v >= lo && v <= hi {
                out.push(v);
            }
        }
        e += 1;
    }
    out
}

fn tick_label(v: f64) -> String {
    if v >= 1.0 {
        format!("{v:.0}")
    } else {
        let digits = (-v.log10()).ceil().max(1.0) as usize;
        format!("{v:.digits$}")
    }
}

/// Plots mean RMSE against median time per sprite, one marker per (mode, M), the map modes'
/// resolutions joined by a thin line, and the Pareto front dashed.
pub fn plot_summaries(summaries: &[Summary], path: &Path) -> Result<()> {
    let (w, h) = (980u32, 660u32);
    let mut pm = Pixmap::new(w, h).ok_or_else(|| Error::Other("cannot allocate the plot".into()))?;
    pm.fill(Color::WHITE);
    let (x0, x1, y0, y1) = (90.0f32, 730.0f32, 60.0f32, 580.0f32);
    let pts: Vec<(f64, f64)> = summaries.iter().map(|s| (s.ms, s.rmse)).collect();
    let finite = |v: f64| v.is_finite() && v > 0.0;
    let xs: Vec<f64> = pts.iter().map(|p| p.0).filter(|&v| finite(v)).collect();
    let ys: Vec<f64> = pts.iter().map(|p| p.1).filter(|&v| finite(v)).collect();
    let (xmin, xmax) = (xs.iter().copied().fold(f64::INFINITY, f64::min), xs.iter().copied().fold(0.0, f64::max));
    let (ymin, ymax) = (ys.iter().copied().fold(f64::INFINITY, f64::min), ys.iter().copied().fold(0.0, f64::max));
    let (lx0, lx1) = if xs.is_empty() { (-1.0, 1.0) } else { (xmin.log10() - 0.15, xmax.log10() + 0.15) };
    let (ly0, ly1) = if ys.is_empty() { (-2.0, 0.0) } else { (ymin.log10() - 0.12, ymax.log10() + 0.12) };
    let px = |v: f64| x0 + ((v.log10() - lx0) / (lx1 - lx0)) as f32 * (x1 - x0);
    let py = |v: f64| y1 - ((v.log10() - ly0) / (ly1 - ly0)) as f32 * (y1 - y0);
    let black = Color::from_rgba8(0, 0, 0, 255);
    let grey = Color::from_rgba8(220, 220, 220, 255);
    let dark = Color::from_rgba8(80, 80, 80, 255);
    for v in ticks(10f64.powf(lx0), 10f64.powf(lx1)) {
        let x = px(v);
        line(&mut pm, &[(x, y0), (x, y1)], grey, 1.0, None);
        let l = tick_label(v);
        text(&mut pm, x as i32 - text_width(&l, 1) / 2, y1 as i32 + 8, &l, 1, dark);
    }
    for v in ticks(10f64.powf(ly0), 10f64.powf(ly1)) {
        let y = py(v);
        line(&mut pm, &[(x0, y), (x1, y)], grey, 1.0, None);
        let l = tick_label(v);
        text(&mut pm, x0 as i32 - 8 - text_width(&l, 1), y as i32 - 4, &l, 1, dark);
    }
    line(&mut pm, &[(x0, y0), (x0, y1), (x1, y1)], black, 1.5, None);
    text(&mut pm, x0 as i32, 16, "Run time against error: shading one sprite", 2, black);
    text(&mut pm, x0 as i32, 40, "mean RMSE vs ray-cast truth (linear RGB, log)", 1, dark);
    let xl = "median time per shaded sprite at the asset's resolution, ms (log)";
    text(&mut pm, ((x0 + x1) as i32 - text_width(xl, 1)) / 2, y1 as i32 + 28, xl, 1, dark);
    // Each map mode's resolutions, joined in order of M.
    for mode in Mode::ALL {
        let mut line_pts: Vec<(usize, (f32, f32))> = summaries
            .iter()
            .filter(|s| s.mode == mode && s.m.is_some() && finite(s.ms) && finite(s.rmse))
            .map(|s| (s.m.unwrap_or(0), (px(s.ms), py(s.rmse))))
            .collect();
        line_pts.sort_by_key(|p| p.0);
        let p: Vec<(f32, f32)> = line_pts.into_iter().map(|p| p.1).collect();
        if p.len() > 1 {
            line(&mut pm, &p, mode_color(mode), 1.0, None);
        }
    }
    // The front of all modes, and of those that need only the RGBA views (not normalmap).
    let front = pareto(&pts);
    let fp: Vec<(f32, f32)> = front.iter().map(|&i| (px(pts[i].0), py(pts[i].1))).collect();
    line(&mut pm, &fp, black, 1.5, Some(vec![6.0, 4.0]));
    let rgba: Vec<(f64, f64)> = summaries
        .iter()
        .map(|s| if s.mode.layers() == Layers::Albedo { (s.ms, s.rmse) } else { (f64::NAN, f64::NAN) })
        .collect();
    let rp: Vec<(f32, f32)> = pareto(&rgba).iter().map(|&i| (px(rgba[i].0), py(rgba[i].1))).collect();
    let blue = Color::from_rgba8(0, 114, 178, 255);
    line(&mut pm, &rp, blue, 1.5, Some(vec![2.0, 3.0]));
    for s in summaries.iter().filter(|s| finite(s.ms) && finite(s.rmse)) {
        marker(&mut pm, s.mode, px(s.ms), py(s.rmse), 6.0);
    }
    // Map modes: the resolutions' labels, or one label when their points coincide.
    for mode in Mode::ALL {
        let mut pts: Vec<(usize, &str, f32, f32)> = summaries
            .iter()
            .filter(|s| s.mode == mode && s.m.is_some() && finite(s.ms) && finite(s.rmse))
            .map(|s| (s.m.unwrap_or(0), s.m_label.as_str(), px(s.ms), py(s.rmse)))
            .collect();
        pts.sort_by_key(|p| p.0);
        let (Some(first), Some(last)) = (pts.first(), pts.last()) else { continue };
        let spread = pts.iter().map(|p| (p.2 - first.2).abs().max((p.3 - first.3).abs())).fold(0.0, f32::max);
        let dy = if mode == Mode::CylinderLiteral { 12 } else { -12 };
        if spread < 24.0 {
            let label = if pts.len() > 1 { format!("M={}..{}", first.1, last.1) } else { format!("M={}", first.1) };
            text(&mut pm, first.2 as i32 + 10, first.3 as i32 + dy - 4, &label, 1, mode_color(mode));
        } else {
            for p in &pts {
                text(&mut pm, p.2 as i32 + 10, p.3 as i32 - 4, &format!("M={}", p.1), 1, mode_color(mode));
            }
        }
    }
    // Legend.
    let lx = x1 as i32 + 30;
    let mut ly = y0 as i32 + 10;
    text(&mut pm, lx, ly - 4, "modes", 1, dark);
    ly += 18;
    for mode in Mode::ALL {
        if !summaries.iter().any(|s| s.mode == mode) {
            continue;
        }
        marker(&mut pm, mode, lx as f32 + 6.0, ly as f32, 5.0);
        text(&mut pm, lx + 20, ly - 4, mode.name(), 1, black);
        ly += 22;
    }
    line(&mut pm, &[(lx as f32, ly as f32), (lx as f32 + 14.0, ly as f32)], black, 1.5, Some(vec![6.0, 4.0]));
    text(&mut pm, lx + 20, ly - 4, "Pareto front", 1, black);
    ly += 22;
    line(&mut pm, &[(lx as f32, ly as f32), (lx as f32 + 14.0, ly as f32)], blue, 1.5, Some(vec![2.0, 3.0]));
    text(&mut pm, lx + 20, ly - 8, "front of the", 1, black);
    text(&mut pm, lx + 20, ly + 2, "RGBA-only modes", 1, black);
    ly += 26;
    text(&mut pm, lx, ly, "map modes: one", 1, dark);
    text(&mut pm, lx, ly + 12, "point per map", 1, dark);
    text(&mut pm, lx, ly + 24, "resolution M", 1, dark);
    pm.save_png(path).map_err(|e| Error::Other(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_front_by_hand() {
        // (time, error): b is slower but better, c is dominated by b, d is slowest and best.
        let p = [(1.0, 0.1), (2.0, 0.05), (3.0, 0.06), (4.0, 0.01)];
        assert_eq!(pareto(&p), vec![0, 1, 3]);
    }

    #[test]
    fn log_ticks() {
        assert_eq!(ticks(0.15, 6.0), vec![0.2, 0.5, 1.0, 2.0, 5.0]);
        assert_eq!(tick_label(0.05), "0.05");
        assert_eq!(tick_label(20.0), "20");
    }

    #[test]
    fn text_draws_pixels() {
        let mut pm = Pixmap::new(40, 10).unwrap();
        text(&mut pm, 0, 0, "A°", 1, Color::BLACK);
        assert!(pm.pixels().iter().any(|p| p.alpha() > 0));
    }
}

//! Pictures of the garment on the body in 3D (paper Fig. 13: levels, stress and sliding on the
//! simulated garment), rendered in software from a fixed camera: an orthographic view along a
//! given direction with z up, a depth buffer, two-sided Lambert shading with the light at the
//! camera, and a colour scale with its numbers. Same data in, same bytes out.

use image::{ImageEncoder, Rgb, RgbImage};
use nalgebra::Vector3;

use super::font::{draw_text, text_width, GLYPH_H};
use super::RenderError;

/// How the triangles of a mesh are coloured.
#[derive(Debug, Clone, Copy)]
pub enum Colouring<'a> {
    /// One colour per triangle.
    PerFace(&'a [Rgb<u8>]),
    /// One colour per vertex, interpolated across each triangle.
    PerVertex(&'a [Rgb<u8>]),
    Uniform(Rgb<u8>),
}

/// A mesh to draw.
#[derive(Debug, Clone, Copy)]
pub struct SceneMesh<'a> {
    pub positions: &'a [Vector3<f64>],
    pub triangles: &'a [[u32; 3]],
    pub colouring: Colouring<'a>,
}

/// One picture panel (e.g. one pose) with a caption.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    pub caption: String,
    pub meshes: Vec<SceneMesh<'a>>,
}

/// The colour key drawn at the right: a continuous scale or a list of named colours.
#[derive(Debug, Clone)]
pub enum Legend {
    /// `colour(t)` for t in [0, 1], labelled `min` at the bottom and `max` at the top.
    Scale {
        title: String,
        min_label: String,
        max_label: String,
        colours: Vec<Rgb<u8>>,
    },
    Swatches {
        title: String,
        entries: Vec<(String, Rgb<u8>)>,
    },
}

/// The fixed camera: looking along `forward` with z up (`forward` must not be vertical).
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub forward: Vector3<f64>,
}

/// Size of one panel in pixels, and of the legend column.
const PANEL_W: u32 = 420;
const PANEL_H: u32 = 620;
const LEGEND_W: u32 = 150;
const CAPTION_H: u32 = 28;
const MARGIN: f64 = 16.0;
const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);
const INK: Rgb<u8> = Rgb([20, 20, 20]);

impl Camera {
    /// Screen right, screen up and depth axes.
    fn axes(&self) -> Option<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> {
        let f = self.forward.try_normalize(1e-12)?;
        let right = f.cross(&Vector3::z()).try_normalize(1e-9)?;
        let up = right.cross(&f);
        Some((right, up, f))
    }
}

/// Draws the panels side by side (all at one scale, so they compare) with the legend on the
/// right, and encodes the picture as PNG.
pub fn scene_png(
    panels: &[Panel<'_>],
    camera: Camera,
    legend: &Legend,
) -> Result<Vec<u8>, RenderError> {
    let Some((right, up, forward)) = camera.axes() else {
        return Err(RenderError::Camera);
    };
    let project = |p: &Vector3<f64>| (p.dot(&right), p.dot(&up), p.dot(&forward));
    // One scale for all panels: the largest extent of any panel.
    let mut extents = Vec::with_capacity(panels.len());
    let mut span: f64 = 0.0;
    for panel in panels {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for mesh in &panel.meshes {
            for tri in mesh.triangles {
                for &v in tri {
                    let Some(p) = mesh.positions.get(v as usize) else {
                        continue;
                    };
                    let (x, y, _) = project(p);
                    lo = [lo[0].min(x), lo[1].min(y)];
                    hi = [hi[0].max(x), hi[1].max(y)];
                }
            }
        }
        if lo[0] > hi[0] {
            return Err(RenderError::EmptyScene);
        }
        span = span
            .max((hi[0] - lo[0]) / (PANEL_W as f64 - 2.0 * MARGIN))
            .max((hi[1] - lo[1]) / ((PANEL_H - CAPTION_H) as f64 - 2.0 * MARGIN));
        extents.push((lo, hi));
    }
    if panels.is_empty() {
        return Err(RenderError::EmptyScene);
    }
    let mm_per_px = span.max(1e-9);
    let width = PANEL_W * panels.len() as u32 + LEGEND_W;
    let mut img = RgbImage::from_pixel(width, PANEL_H, BACKGROUND);
    for (k, (panel, (lo, hi))) in panels.iter().zip(&extents).enumerate() {
        let x_offset = (k as u32 * PANEL_W) as f64;
        let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let (cx, cy) = (
            x_offset + 0.5 * PANEL_W as f64,
            CAPTION_H as f64 + 0.5 * (PANEL_H - CAPTION_H) as f64,
        );
        let to_screen = |p: &Vector3<f64>| {
            let (x, y, z) = project(p);
            (
                cx + (x - centre[0]) / mm_per_px,
                cy - (y - centre[1]) / mm_per_px,
                z,
            )
        };
        let mut depth = vec![f64::INFINITY; (PANEL_W * PANEL_H) as usize];
        for mesh in &panel.meshes {
            draw_mesh(
                &mut img,
                &mut depth,
                k as u32 * PANEL_W,
                mesh,
                &to_screen,
                &forward,
            );
        }
        let caption_x =
            k as u32 * PANEL_W + (PANEL_W.saturating_sub(text_width(&panel.caption, 2))) / 2;
        draw_text(&mut img, caption_x, 8, &panel.caption, 2, INK);
    }
    draw_legend(&mut img, PANEL_W * panels.len() as u32, legend);
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(img.as_raw(), width, PANEL_H, image::ExtendedColorType::Rgb8)
        .map_err(|e| RenderError::Encode(e.to_string()))?;
    Ok(out)
}

/// Rasterises one mesh into the panel starting at image column `x0`.
fn draw_mesh(
    img: &mut RgbImage,
    depth: &mut [f64],
    x0: u32,
    mesh: &SceneMesh<'_>,
    to_screen: &impl Fn(&Vector3<f64>) -> (f64, f64, f64),
    forward: &Vector3<f64>,
) {
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let Some(corners) = tri
            .iter()
            .map(|&v| mesh.positions.get(v as usize))
            .collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        let normal = (corners[1] - corners[0]).cross(&(corners[2] - corners[0]));
        let Some(normal) = normal.try_normalize(1e-12) else {
            continue;
        };
        let light = 0.35 + 0.65 * normal.dot(forward).abs();
        let colour_at = |k: usize| -> [f64; 3] {
            let c = match mesh.colouring {
                Colouring::PerFace(colours) => colours.get(t).copied().unwrap_or(INK),
                Colouring::PerVertex(colours) => {
                    colours.get(tri[k] as usize).copied().unwrap_or(INK)
                }
                Colouring::Uniform(c) => c,
            };
            c.0.map(|u| u as f64)
        };
        let colours = [colour_at(0), colour_at(1), colour_at(2)];
        let s: Vec<(f64, f64, f64)> = corners.iter().map(|p| to_screen(p)).collect();
        let area = (s[1].0 - s[0].0) * (s[2].1 - s[0].1) - (s[2].0 - s[0].0) * (s[1].1 - s[0].1);
        if area.abs() < 1e-12 {
            continue;
        }
        let min_x = s
            .iter()
            .map(|p| p.0)
            .fold(f64::INFINITY, f64::min)
            .floor()
            .max(x0 as f64);
        let max_x = s
            .iter()
            .map(|p| p.0)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min((x0 + PANEL_W - 1) as f64);
        let min_y = s
            .iter()
            .map(|p| p.1)
            .fold(f64::INFINITY, f64::min)
            .floor()
            .max(0.0);
        let max_y = s
            .iter()
            .map(|p| p.1)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min((PANEL_H - 1) as f64);
        if min_x > max_x || min_y > max_y {
            continue;
        }
        for py in min_y as u32..=max_y as u32 {
            for px in min_x as u32..=max_x as u32 {
                let (x, y) = (px as f64 + 0.5, py as f64 + 0.5);
                let w0 = ((s[1].0 - x) * (s[2].1 - y) - (s[2].0 - x) * (s[1].1 - y)) / area;
                let w1 = ((s[2].0 - x) * (s[0].1 - y) - (s[0].0 - x) * (s[2].1 - y)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * s[0].2 + w1 * s[1].2 + w2 * s[2].2;
                let slot = (py * PANEL_W + (px - x0)) as usize;
                if z >= depth[slot] {
                    continue;
                }
                depth[slot] = z;
                let rgb = [0, 1, 2].map(|c| {
                    let v = w0 * colours[0][c] + w1 * colours[1][c] + w2 * colours[2][c];
                    (v * light).round().clamp(0.0, 255.0) as u8
                });
                img.put_pixel(px, py, Rgb(rgb));
            }
        }
    }
}

fn draw_legend(img: &mut RgbImage, x0: u32, legend: &Legend) {
    let x = x0 + 14;
    match legend {
        Legend::Scale {
            title,
            min_label,
            max_label,
            colours,
        } => {
            draw_text(img, x, 40, title, 2, INK);
            let (top, bottom) = (80u32, PANEL_H - 60);
            let bar_w = 28;
            let n = colours.len().max(1);
            for py in top..bottom {
                let t = (bottom - 1 - py) as f64 / (bottom - 1 - top).max(1) as f64;
                let i = ((t * (n - 1) as f64).round() as usize).min(n - 1);
                let c = colours.get(i).copied().unwrap_or(INK);
                for px in x..x + bar_w {
                    img.put_pixel(px, py, c);
                }
            }
            draw_text(img, x + bar_w + 6, top, max_label, 2, INK);
            draw_text(img, x + bar_w + 6, bottom - GLYPH_H * 2, min_label, 2, INK);
        }
        Legend::Swatches { title, entries } => {
            draw_text(img, x, 40, title, 2, INK);
            for (k, (name, colour)) in entries.iter().enumerate() {
                let y = 80 + k as u32 * 34;
                for py in y..y + 22 {
                    for px in x..x + 22 {
                        img.put_pixel(px, py, *colour);
                    }
                }
                draw_text(img, x + 30, y + 4, name, 2, INK);
            }
        }
    }
}

/// Stops of the colour scale: dark blue → teal → yellow (like viridis), low values first.
const STOPS: [[f64; 3]; 5] = [
    [68.0, 1.0, 84.0],
    [59.0, 82.0, 139.0],
    [33.0, 145.0, 140.0],
    [94.0, 201.0, 98.0],
    [253.0, 231.0, 37.0],
];

/// `n` (at least 2) colours of the scale, low values first.
pub fn scale_colours(n: usize) -> Vec<Rgb<u8>> {
    let n = n.max(2);
    (0..n)
        .map(|i| colour_of(i as f64 / (n - 1) as f64))
        .collect()
}

/// The scale colour of `t` in [0, 1] (clamped; not-a-number is the low end).
pub fn colour_of(t: f64) -> Rgb<u8> {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    Rgb([0, 1, 2].map(|c| (STOPS[i][c] + (STOPS[i + 1][c] - STOPS[i][c]) * f).round() as u8))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::Hemisphere;

    #[test]
    fn a_hemisphere_is_drawn_in_its_colours_with_a_legend() {
        let mesh = Hemisphere {
            radius_mm: 50.0,
            edge_mm: 8.0,
        }
        .build()
        .expect("valid");
        let red = Rgb([200, 20, 20]);
        let colours = vec![red; mesh.triangle_count()];
        let panels = vec![
            Panel {
                caption: "pose 0".into(),
                meshes: vec![SceneMesh {
                    positions: &mesh.positions,
                    triangles: &mesh.triangles,
                    colouring: Colouring::PerFace(&colours),
                }],
            },
            Panel {
                caption: "pose 9".into(),
                meshes: vec![SceneMesh {
                    positions: &mesh.positions,
                    triangles: &mesh.triangles,
                    colouring: Colouring::Uniform(Rgb([20, 20, 200])),
                }],
            },
        ];
        let legend = Legend::Scale {
            title: "kPa".into(),
            min_label: "0".into(),
            max_label: "3.9".into(),
            colours: scale_colours(16),
        };
        let camera = Camera {
            forward: Vector3::new(-1.0, 0.0, 0.0),
        };
        let png = scene_png(&panels, camera, &legend).expect("drawn");
        let img = image::load_from_memory(&png).expect("png").to_rgb8();
        assert_eq!(img.width(), 2 * PANEL_W + LEGEND_W);
        // Shaded reds in the left panel, blues in the right one, none of the other.
        let reddish = |p: &Rgb<u8>| p.0[0] > 60 && p.0[2] < p.0[0] / 3;
        let bluish = |p: &Rgb<u8>| p.0[2] > 60 && p.0[0] < p.0[2] / 3;
        let left = (0..PANEL_W).flat_map(|x| (0..PANEL_H).map(move |y| (x, y)));
        let (mut r, mut b) = (0, 0);
        for (x, y) in left {
            let p = img.get_pixel(x, y);
            r += usize::from(reddish(p));
            b += usize::from(bluish(p));
        }
        assert!(r > 10_000 && b == 0, "red {r} blue {b}");
        assert_eq!(png, scene_png(&panels, camera, &legend).expect("drawn"));
        assert!(matches!(
            scene_png(
                &panels,
                Camera {
                    forward: Vector3::z()
                },
                &legend
            ),
            Err(RenderError::Camera)
        ));
    }
}

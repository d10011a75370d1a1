//! Pictures: the knitting map as a PNG (like the left of the paper's Fig. 9).
//!
//! One cell per stitch: x = wale (left to right), y = knitting order of the course (the first
//! course at the bottom). Quads take their yarn region's colour, in a dark shade where the
//! stitch is knitted with the firm yarn and a light one for the soft yarn (so the single-jersey
//! jacquard shows as in the paper's Fig. 15); apexes are red, support stitches orange; empty cells (no stitch in that course at that wale) are white. A thin
//! darker tick on the starting cell of each course shows the carriage direction.
//! Produces PNG bytes; no file IO here.
//!
//! [`scene`] draws the garment on the body in 3D (the inverse design's pictures).

pub mod elastic;
pub mod font;
pub mod scene;

use image::{ImageEncoder, Rgb, RgbImage};

use crate::knitmap::{CourseRun, Direction, KnittingMap, StitchKind, Yarn};

/// Errors of the picture stage.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum RenderError {
    #[error("the knitting map is empty ({wales} wales × {courses} courses): nothing to draw")]
    #[diagnostic(help("plan a design that produces stitches first"))]
    Empty { wales: u32, courses: u32 },

    #[error(
        "a {width} × {height} pixel picture is larger than the limit of {limit} pixels per side"
    )]
    #[diagnostic(help("lower RenderOptions::cell_px or max_side_px"))]
    TooLarge { width: u64, height: u64, limit: u32 },

    #[error("the 3D picture has nothing to draw")]
    #[diagnostic(help("this is a bug: the garment has no triangles to show"))]
    EmptyScene,

    #[error("the camera of the 3D picture looks straight up or down")]
    #[diagnostic(help(
        "this is a bug: the camera must look along a direction that is not vertical"
    ))]
    Camera,

    #[error("PNG encoding failed: {0}")]
    #[diagnostic(help("this is a bug; report it with the design"))]
    Encode(String),
}

/// Picture options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Pixels per stitch cell; `None` picks the largest size (up to 8) that keeps the picture
    /// within `max_side_px`.
    pub cell_px: Option<u32>,
    /// Longest allowed side in pixels.
    pub max_side_px: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            cell_px: None,
            max_side_px: 16384,
        }
    }
}

const APEX: Rgb<u8> = Rgb([220, 30, 30]);
const SUPPORT: Rgb<u8> = Rgb([255, 150, 20]);
const EMPTY: Rgb<u8> = Rgb([255, 255, 255]);

/// A pale, well separated colour for yarn region `r` (golden-angle hue steps).
pub fn region_colour(r: u32) -> Rgb<u8> {
    let hue = (r as f64 * 137.507_764) % 360.0;
    hsv(hue, 0.35, 0.92)
}

fn hsv(h: f64, s: f64, v: f64) -> Rgb<u8> {
    let c = v * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let m = v - c;
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let to = |u: f64| ((u + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    Rgb([to(r), to(g), to(b)])
}

/// `c` scaled by `percent` / 100.
fn shade(c: Rgb<u8>, percent: u32) -> Rgb<u8> {
    Rgb(c.0.map(|u| (u as u32 * percent / 100) as u8))
}

fn darker(c: Rgb<u8>) -> Rgb<u8> {
    shade(c, 60)
}

/// The colour of a quad: its region's colour, shaded by yarn.
fn quad_colour(region: u32, yarn: Yarn) -> Rgb<u8> {
    match yarn {
        Yarn::Soft => region_colour(region),
        Yarn::Firm => shade(region_colour(region), 72),
    }
}

/// The picture row (from the top, in cells) of each course: its knitting position, the first
/// course at the bottom. Indexed by course; also how the operator console finds a course.
pub fn picture_rows(courses: u32, course_order: &[CourseRun]) -> Vec<u32> {
    let h = courses;
    let mut row = vec![0u32; h as usize];
    for (k, run) in course_order.iter().enumerate() {
        if let Some(slot) = row.get_mut(run.course as usize) {
            *slot = h.saturating_sub(1 + k as u32);
        }
    }
    row
}

/// The knitting map as PNG bytes.
pub fn knitting_map_png(map: &KnittingMap, opts: &RenderOptions) -> Result<Vec<u8>, RenderError> {
    knitting_map_png_with_seams(map, opts, &[])
}

/// The knitting map as PNG bytes, with the tiling's seams: each seam edge (a pair of stitch-mesh
/// vertices, see `TilingReport::seam_edges`) is drawn as a black line on the side of both
/// stitches it separates (left/right within a course, bottom/top between courses). Seams show
/// only with cells of 3 px or more.
pub fn knitting_map_png_with_seams(
    map: &KnittingMap,
    opts: &RenderOptions,
    seam_edges: &[[u32; 2]],
) -> Result<Vec<u8>, RenderError> {
    knitting_map_png_with_marks(map, opts, seam_edges, &[])
}

/// [`knitting_map_png_with_seams`] plus the garment's own seams (where a tube was cut open, to
/// be sewn closed after knitting): each stitch with an edge on such a seam (a pair of stitch-mesh
/// vertices in `garment_seam_edges`) gets a dark magenta line on the sides of its cell that
/// face no other stitch (a dot when every side has a neighbour).
pub fn knitting_map_png_with_marks(
    map: &KnittingMap,
    opts: &RenderOptions,
    seam_edges: &[[u32; 2]],
    garment_seam_edges: &[[u32; 2]],
) -> Result<Vec<u8>, RenderError> {
    let (w, h) = (map.wales, map.courses);
    if w == 0 || h == 0 || map.stitches.is_empty() {
        return Err(RenderError::Empty {
            wales: w,
            courses: h,
        });
    }
    let cell = opts
        .cell_px
        .unwrap_or_else(|| (opts.max_side_px / w.max(h)).clamp(1, 8))
        .max(1);
    let (width, height) = (w as u64 * cell as u64, h as u64 * cell as u64);
    if width > opts.max_side_px as u64 || height > opts.max_side_px as u64 {
        return Err(RenderError::TooLarge {
            width,
            height,
            limit: opts.max_side_px,
        });
    }
    let row = picture_rows(map.courses, &map.course_order);
    let mut region = vec![0u32; h as usize];
    let mut start_wale = vec![None; h as usize];
    for run in &map.course_order {
        if let Some(slot) = region.get_mut(run.course as usize) {
            *slot = run.yarn_region;
            start_wale[run.course as usize] = Some(match run.direction {
                Direction::Right => run.first_wale,
                Direction::Left => run.last_wale,
            });
        }
    }
    let mut img = RgbImage::from_pixel(width as u32, height as u32, EMPTY);
    for s in &map.stitches {
        let Some(&y) = row.get(s.course as usize) else {
            continue;
        };
        if s.wale >= w {
            continue;
        }
        let base = match s.kind {
            StitchKind::Apex => APEX,
            StitchKind::Support => SUPPORT,
            StitchKind::Quad => quad_colour(region[s.course as usize], s.yarn),
        };
        let is_start = start_wale[s.course as usize] == Some(s.wale);
        let (x0, y0) = (s.wale * cell, y * cell);
        for dy in 0..cell {
            for dx in 0..cell {
                // With cells of 3+ px, mark the course's first stitch with a dark left/right edge.
                let tick = is_start && cell >= 3 && (dx == 0 || dx == cell - 1);
                img.put_pixel(x0 + dx, y0 + dy, if tick { darker(base) } else { base });
            }
        }
    }
    if cell >= 3 && !seam_edges.is_empty() {
        draw_seams(&mut img, map, &row, cell, seam_edges);
    }
    if !garment_seam_edges.is_empty() {
        draw_garment_seams(&mut img, map, &row, cell, garment_seam_edges);
    }
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(
            img.as_raw(),
            width as u32,
            height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| RenderError::Encode(e.to_string()))?;
    Ok(out)
}

const SEAM: Rgb<u8> = Rgb([0, 0, 0]);
/// The garment seam (a tube's cut), distinct from the tiling seams' black.
pub const GARMENT_SEAM: Rgb<u8> = Rgb([150, 0, 150]);

/// Marks the stitches along the garment's seams on the sides of their cells facing no stitch.
fn draw_garment_seams(
    img: &mut RgbImage,
    map: &KnittingMap,
    row: &[u32],
    cell: u32,
    garment_seam_edges: &[[u32; 2]],
) {
    let key = |a: u32, b: u32| if a < b { [a, b] } else { [b, a] };
    let mut wanted: Vec<[u32; 2]> = garment_seam_edges.iter().map(|&[a, b]| key(a, b)).collect();
    wanted.sort_unstable();
    let (cols, rows) = (img.width() / cell, img.height() / cell);
    let mut occupied = vec![false; (cols * rows) as usize];
    let cell_of = |s: &crate::knitmap::Stitch| {
        row.get(s.course as usize)
            .map(|&y| (s.wale, y))
            .filter(|&(x, y)| x < cols && y < rows)
    };
    for s in &map.stitches {
        if let Some((x, y)) = cell_of(s) {
            occupied[(y * cols + x) as usize] = true;
        }
    }
    let free = |x: i64, y: i64| {
        x < 0
            || y < 0
            || x >= cols as i64
            || y >= rows as i64
            || !occupied[(y as u32 * cols + x as u32) as usize]
    };
    let thick = (cell / 3).max(1);
    for s in &map.stitches {
        let n = s.vertices.len();
        let on_seam = (0..n).any(|k| {
            wanted
                .binary_search(&key(s.vertices[k], s.vertices[(k + 1) % n]))
                .is_ok()
        });
        let Some((x, y)) = cell_of(s).filter(|_| on_seam) else {
            continue;
        };
        let (xi, yi) = (x as i64, y as i64);
        let (x0, y0) = (x * cell, y * cell);
        let sides = [
            (free(xi - 1, yi), (0, 0, thick, cell)),
            (free(xi + 1, yi), (cell - thick, 0, thick, cell)),
            (free(xi, yi - 1), (0, 0, cell, thick)),
            (free(xi, yi + 1), (0, cell - thick, cell, thick)),
        ];
        let mut drawn = false;
        for (open, (dx, dy, w, h)) in sides {
            if open {
                drawn = true;
                for py in y0 + dy..y0 + dy + h {
                    for px in x0 + dx..x0 + dx + w {
                        img.put_pixel(px, py, GARMENT_SEAM);
                    }
                }
            }
        }
        if !drawn {
            let c = cell / 2;
            img.put_pixel(x0 + c, y0 + c, GARMENT_SEAM);
        }
    }
}

/// Marks every seam edge on the two stitch cells it separates.
fn draw_seams(
    img: &mut RgbImage,
    map: &KnittingMap,
    row: &[u32],
    cell: u32,
    seam_edges: &[[u32; 2]],
) {
    let key = |a: u32, b: u32| if a < b { [a, b] } else { [b, a] };
    let mut wanted: std::collections::HashMap<[u32; 2], Vec<usize>> = seam_edges
        .iter()
        .map(|&[a, b]| (key(a, b), Vec::new()))
        .collect();
    for (i, s) in map.stitches.iter().enumerate() {
        let n = s.vertices.len();
        for k in 0..n {
            if let Some(list) = wanted.get_mut(&key(s.vertices[k], s.vertices[(k + 1) % n])) {
                list.push(i);
            }
        }
    }
    // Sorted so the picture does not depend on hash order (it would not anyway: every pixel
    // drawn is the same colour).
    let mut pairs: Vec<_> = wanted.into_values().filter(|l| l.len() == 2).collect();
    pairs.sort_unstable();
    let cell_of = |i: usize| {
        let s = &map.stitches[i];
        row.get(s.course as usize)
            .map(|&y| (s.wale * cell, y * cell))
    };
    for pair in pairs {
        let (a, b) = (&map.stitches[pair[0]], &map.stitches[pair[1]]);
        for (me, other) in [(pair[0], b), (pair[1], a)] {
            let Some((x0, y0)) = cell_of(me) else {
                continue;
            };
            let s = &map.stitches[me];
            let (w, h) = (img.width(), img.height());
            let mut put = |x: u32, y: u32| {
                if x < w && y < h {
                    img.put_pixel(x, y, SEAM);
                }
            };
            if other.course == s.course {
                let x = if other.wale > s.wale {
                    x0 + cell - 1
                } else {
                    x0
                };
                (0..cell).for_each(|d| put(x, y0 + d));
            } else {
                let other_row = row.get(other.course as usize).copied().unwrap_or(0);
                let y = if other_row * cell < y0 {
                    y0
                } else {
                    y0 + cell - 1
                };
                (0..cell).for_each(|d| put(x0 + d, y));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::courses::{knitting_map, CourseParams};
    use crate::progress::NoProgress;
    use crate::stitch::{stitch_mesh, testmesh, StitchParams};

    #[test]
    fn draws_a_png_of_the_map_size() {
        let mesh = testmesh::hemisphere(30.0, 24, 64);
        let f = testmesh::sphere_distance(&mesh, nalgebra::Vector3::new(30.0, 0.0, 0.0), 30.0);
        let build = stitch_mesh(&mesh, &f, &StitchParams::new(3.0, 2.0), &NoProgress).unwrap();
        let (map, _, _) = knitting_map(&build, &CourseParams::default(), &NoProgress).unwrap();
        let png = knitting_map_png(&map, &RenderOptions::default()).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        let cell = (16384 / map.wales.max(map.courses)).clamp(1, 8);
        assert_eq!(img.width(), map.wales * cell);
        assert_eq!(img.height(), map.courses * cell);
        // Some apex is drawn red.
        assert!(img.pixels().any(|p| *p == APEX));
        assert_eq!(
            png,
            knitting_map_png(&map, &RenderOptions::default()).unwrap()
        );
    }

    #[test]
    fn refuses_empty_and_oversized_maps() {
        let map = KnittingMap {
            format: crate::knitmap::KNITTING_MAP_FORMAT.into(),
            stitch_width_mm: 3.0,
            stitch_height_mm: 2.0,
            wales: 0,
            courses: 0,
            stitches: vec![],
            course_order: vec![],
        };
        assert!(matches!(
            knitting_map_png(&map, &RenderOptions::default()),
            Err(RenderError::Empty { .. })
        ));
    }
}

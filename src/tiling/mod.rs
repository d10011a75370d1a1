//! Single-jersey jacquard tiling: pattern library, MST seams, float control (paper §5.2).
//!
//! [`tile`] segments the stitch mesh into regions of one material level (connected stitches with
//! the same pattern), floods pattern coordinates over each region and writes every stitch's
//! level, pattern, pattern coordinate and yarn. With [`SeamMode::Mst`] the flood does not cross
//! the paths of a minimal spanning tree joining the region's singular vertices to its boundary,
//! so seams run along that tree; [`SeamMode::Bfs`] is plain breadth-first flooding. The report
//! always gives the seam length of both, so the gain is visible.

pub mod floats;
pub mod flood;
pub mod seams;
pub mod synthetic;
pub mod topology;

use serde::{Deserialize, Serialize};

use crate::knitmap::{KnittingMap, StitchMesh, Yarn};
use crate::material::{PatternError, PatternLibrary};
use crate::progress::Progress;

pub use flood::SeamLength;

use flood::TileSize;
use topology::{Topology, NONE};

/// Errors of the tiling stage.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum TilingError {
    #[error(transparent)]
    #[diagnostic(transparent)]
    Pattern(#[from] PatternError),

    #[error("{found} stitch levels given for {expected} stitches")]
    #[diagnostic(help(
        "pass one material level per stitch of the knitting map (compensate::carry_levels gives them)"
    ))]
    LevelCount { expected: usize, found: usize },

    #[error("stitch {stitch} (course {course}, wale {wale}) has {count} vertices")]
    #[diagnostic(help("stitches are quads or triangles of the stitch mesh"))]
    DegenerateStitch {
        stitch: usize,
        course: u32,
        wale: u32,
        count: usize,
    },

    #[error(
        "stitch {stitch} (course {course}, wale {wale}) uses vertex {vertex}, but the stitch mesh has {vertices} vertices"
    )]
    #[diagnostic(help("the knitting map and the stitch mesh must come from the same run"))]
    VertexOutOfRange {
        stitch: usize,
        course: u32,
        wale: u32,
        vertex: u32,
        vertices: usize,
    },
}

pub use crate::design::SeamMode;

/// Options of [`tile`].
#[derive(Debug, Clone, Default)]
pub struct TilingOptions {
    pub seams: SeamMode,
    /// Also list the seam edges (stitch-mesh vertex pairs) of the chosen tiling in the report,
    /// e.g. to draw them on the knitting map picture.
    pub collect_seam_edges: bool,
}

/// One region of one pattern.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegionReport {
    pub region: u32,
    pub level: u8,
    pub pattern: String,
    pub stitches: usize,
    /// Vertices around which the pattern cannot close (the sources of seams).
    pub singular_vertices: usize,
    /// Stitch-mesh edges on the MST paths.
    pub mst_path_edges: usize,
    pub seam_mst: SeamLength,
    pub seam_bfs: SeamLength,
}

/// What [`tile`] did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TilingReport {
    /// The flooding whose coordinates were written to the map.
    pub seams: SeamMode,
    /// Total seam length L̄ of the MST tiling and of plain BFS flooding.
    pub seam_mst: SeamLength,
    pub seam_bfs: SeamLength,
    /// Edges between stitches of different regions (pattern changes, not seams).
    pub region_boundary: SeamLength,
    pub firm_stitches: usize,
    pub soft_stitches: usize,
    pub regions: Vec<RegionReport>,
    /// Seam edges of the chosen tiling (only with `collect_seam_edges`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub seam_edges: Vec<[u32; 2]>,
}

/// Connected regions of equal level: region id per stitch, and each region's stitches in index
/// order (so the first is the flood seed).
fn segment(topo: &Topology, levels: &[u8]) -> (Vec<u32>, Vec<Vec<u32>>) {
    let n = levels.len();
    let mut region_of = vec![NONE; n];
    let mut regions: Vec<Vec<u32>> = Vec::new();
    let mut stack = Vec::new();
    for seed in 0..n {
        if region_of[seed] != NONE {
            continue;
        }
        let r = regions.len() as u32;
        let mut faces = vec![seed as u32];
        region_of[seed] = r;
        stack.push(seed as u32);
        while let Some(f) = stack.pop() {
            for side in topo.sides(f as usize) {
                let g = topo.side_neighbour[side];
                if g != NONE && region_of[g as usize] == NONE && levels[g as usize] == levels[seed]
                {
                    region_of[g as usize] = r;
                    faces.push(g);
                    stack.push(g);
                }
            }
        }
        faces.sort_unstable();
        regions.push(faces);
    }
    (region_of, regions)
}

/// Vertices on an edge that is not interior to one region (mesh boundary, region change or
/// non-manifold edge).
fn boundary_vertices(topo: &Topology, region_of: &[u32], vertex_count: usize) -> Vec<bool> {
    let mut boundary = vec![false; vertex_count];
    for (e, [a, b]) in topo.edge_faces.iter().enumerate() {
        let interior = *a != NONE && *b != NONE && region_of[*a as usize] == region_of[*b as usize];
        if !interior {
            for v in topo.edge_vertices[e] {
                boundary[v as usize] = true;
            }
        }
    }
    boundary
}

/// Tiles the knitting map: fills each stitch's `level`, `pattern`, `pattern_coord` and `yarn`
/// from `stitch_levels` (one per stitch) and the library.
pub fn tile(
    map: &mut KnittingMap,
    stitch_mesh: &StitchMesh,
    stitch_levels: &[u8],
    lib: &PatternLibrary,
    options: &TilingOptions,
    progress: &dyn Progress,
) -> Result<TilingReport, TilingError> {
    let n = map.stitches.len();
    // Stitches tiled so far, region by region.
    progress.stage("tiling", n as u64);
    let mut tiled = 0u64;
    if stitch_levels.len() != n {
        return Err(TilingError::LevelCount {
            expected: n,
            found: stitch_levels.len(),
        });
    }
    lib.require_levels(stitch_levels)?;
    let topo = Topology::build(map, stitch_mesh)?;
    let (region_of, regions) = segment(&topo, stitch_levels);
    let boundary = boundary_vertices(&topo, &region_of, stitch_mesh.vertices.len());

    let stitches = &map.stitches;
    let mut bfs_coords = vec![[0u32; 2]; n];
    let mut mst_coords = vec![[0u32; 2]; n];
    let mut assigned = vec![false; n];
    let mut cut = vec![false; topo.edge_vertices.len()];
    let mut scratch = seams::Scratch::new(stitch_mesh.vertices.len());
    let mut reports = Vec::with_capacity(regions.len());
    let mut seam_edges = Vec::new();
    let mut region_patterns = Vec::with_capacity(regions.len());

    for (r, faces) in regions.iter().enumerate() {
        let r32 = r as u32;
        let level = stitch_levels[faces[0] as usize];
        let pattern = lib.for_level(level)?;
        let size = TileSize {
            rows: pattern.rows() as i64,
            cols: pattern.cols() as i64,
        };
        flood::flood_region(
            &topo,
            stitches,
            &region_of,
            r32,
            faces,
            size,
            None,
            &mut bfs_coords,
            &mut assigned,
        );
        let cuts = seams::plan_cuts(
            &topo,
            stitches,
            &region_of,
            r32,
            faces,
            &boundary,
            size,
            &mut scratch,
            &mut cut,
        );
        for &f in faces {
            assigned[f as usize] = false;
        }
        flood::flood_region(
            &topo,
            stitches,
            &region_of,
            r32,
            faces,
            size,
            Some(&cut),
            &mut mst_coords,
            &mut assigned,
        );
        let chosen = match options.seams {
            SeamMode::Mst => &mst_coords,
            SeamMode::Bfs => &bfs_coords,
        };
        if options.collect_seam_edges {
            flood::measure_seam(
                &topo,
                stitches,
                &region_of,
                r32,
                faces,
                size,
                chosen,
                Some(&mut seam_edges),
            );
        }
        let seam_mst = flood::measure_seam(
            &topo,
            stitches,
            &region_of,
            r32,
            faces,
            size,
            &mst_coords,
            None,
        );
        let seam_bfs = flood::measure_seam(
            &topo,
            stitches,
            &region_of,
            r32,
            faces,
            size,
            &bfs_coords,
            None,
        );
        reports.push(RegionReport {
            region: r32,
            level,
            pattern: pattern.name.clone(),
            stitches: faces.len(),
            singular_vertices: cuts.singular_vertices,
            mst_path_edges: cuts.cut_edges,
            seam_mst,
            seam_bfs,
        });
        region_patterns.push(pattern);
        tiled += faces.len() as u64;
        progress.advance(tiled);
    }

    let chosen = match options.seams {
        SeamMode::Mst => &mst_coords,
        SeamMode::Bfs => &bfs_coords,
    };
    let (mut firm, mut soft) = (0, 0);
    for (s, stitch) in map.stitches.iter_mut().enumerate() {
        let pattern = region_patterns[region_of[s] as usize];
        let [row, col] = chosen[s];
        stitch.level = stitch_levels[s];
        stitch.pattern = Some(pattern.name.clone());
        stitch.pattern_coord = [row, col];
        stitch.yarn = pattern.yarn_at(row, col);
        match stitch.yarn {
            Yarn::Firm => firm += 1,
            Yarn::Soft => soft += 1,
        }
    }
    let mut region_boundary = SeamLength::default();
    for (e, [a, b]) in topo.edge_faces.iter().enumerate() {
        if *a != NONE && *b != NONE && region_of[*a as usize] != region_of[*b as usize] {
            region_boundary.add(SeamLength {
                edges: 1,
                mm: topo.edge_length[e],
            });
        }
    }
    let mut seam_mst = SeamLength::default();
    let mut seam_bfs = SeamLength::default();
    for r in &reports {
        seam_mst.add(r.seam_mst);
        seam_bfs.add(r.seam_bfs);
    }
    Ok(TilingReport {
        seams: options.seams,
        seam_mst,
        seam_bfs,
        region_boundary,
        firm_stitches: firm,
        soft_stitches: soft,
        regions: reports,
        seam_edges,
    })
}

#[cfg(test)]
mod tests {
    use super::synthetic::{dome_heights, triple_peak_heights, SyntheticSheet};
    use super::*;
    use crate::progress::NoProgress;

    fn lib() -> PatternLibrary {
        PatternLibrary::bundled().unwrap()
    }

    fn run(sheet: &SyntheticSheet, levels: &[u8], seams: SeamMode) -> (KnittingMap, TilingReport) {
        let mut map = sheet.map.clone();
        let report = tile(
            &mut map,
            &sheet.mesh,
            levels,
            &lib(),
            &TilingOptions {
                seams,
                collect_seam_edges: true,
            },
            &NoProgress,
        )
        .unwrap();
        (map, report)
    }

    #[test]
    fn a_grid_tiles_without_seams_and_follows_the_tile() {
        let sheet = SyntheticSheet::new(&[12.0; 9], 1.25, 1.0);
        let levels = vec![1u8; sheet.map.stitches.len()];
        let (map, report) = run(&sheet, &levels, SeamMode::Mst);
        assert_eq!(report.seam_mst.edges, 0);
        assert_eq!(report.seam_bfs.edges, 0);
        assert_eq!(report.regions.len(), 1);
        assert_eq!(report.regions[0].singular_vertices, 0);
        let pattern = lib().for_level(1).unwrap().clone();
        // Consistent everywhere: the coordinate is the grid position shifted by the seed's.
        let (m, n) = (pattern.rows() as u32, pattern.cols() as u32);
        let s0 = &map.stitches[0];
        for s in &map.stitches {
            let row = (s.course + m - s0.course % m) % m;
            let col = (s.wale + n - s0.wale % n) % n;
            assert_eq!(s.pattern_coord, [row, col]);
            assert_eq!(s.yarn, pattern.yarn_at(row, col));
            assert_eq!(s.pattern.as_deref(), Some(pattern.name.as_str()));
            assert_eq!(s.level, 1);
        }
        assert_eq!(
            report.firm_stitches + report.soft_stitches,
            map.stitches.len()
        );
    }

    fn assert_mst_beats_bfs(sheet: &SyntheticSheet, what: &str) {
        let levels = vec![0u8; sheet.map.stitches.len()];
        let (_, report) = run(sheet, &levels, SeamMode::Mst);
        let (_, bfs) = run(sheet, &levels, SeamMode::Bfs);
        eprintln!(
            "{what}: {} stitches, {} singular, MST {} edges {:.1} mm, BFS {} edges {:.1} mm",
            sheet.map.stitches.len(),
            report.regions[0].singular_vertices,
            report.seam_mst.edges,
            report.seam_mst.mm,
            report.seam_bfs.edges,
            report.seam_bfs.mm
        );
        assert!(report.regions[0].singular_vertices > 10);
        assert!(report.seam_mst.edges > 0);
        assert!(
            report.seam_mst.mm < 0.6 * report.seam_bfs.mm,
            "{what}: MST {:?} vs BFS {:?}",
            report.seam_mst,
            report.seam_bfs
        );
        // Both modes report the same two lengths; the chosen coordinates differ.
        assert_eq!(report.seam_mst, bfs.seam_mst);
        assert_eq!(report.seam_bfs, bfs.seam_bfs);
        assert_eq!(report.seam_edges.len() as u64, report.seam_mst.edges);
        assert_eq!(bfs.seam_edges.len() as u64, bfs.seam_bfs.edges);
    }

    #[test]
    fn mst_seams_are_much_shorter_than_bfs_on_a_dome() {
        let sheet = SyntheticSheet::new(&dome_heights(80, 60.0, 1.0), 1.25, 1.0);
        assert_mst_beats_bfs(&sheet, "dome");
    }

    #[test]
    fn mst_seams_are_much_shorter_than_bfs_on_a_triple_peak() {
        let sheet = SyntheticSheet::new(&triple_peak_heights(90, 60.0, 1.0), 1.25, 1.0);
        assert_mst_beats_bfs(&sheet, "triple peak");
    }

    #[test]
    fn regions_get_their_own_patterns() {
        let sheet = SyntheticSheet::new(&dome_heights(40, 30.0, 1.0), 1.25, 1.0);
        let levels: Vec<u8> = sheet
            .map
            .stitches
            .iter()
            .map(|s| if s.wale < 20 { 0 } else { 2 })
            .collect();
        let (map, report) = run(&sheet, &levels, SeamMode::Mst);
        assert_eq!(report.regions.len(), 2);
        assert!(report.region_boundary.edges > 0);
        for s in &map.stitches {
            let want = if s.wale < 20 { "A-firm" } else { "C-soft" };
            assert_eq!(s.pattern.as_deref(), Some(want));
        }
        // The soft pattern is mostly soft yarn.
        let soft_right = map
            .stitches
            .iter()
            .filter(|s| s.wale >= 20 && s.yarn == Yarn::Soft)
            .count();
        let right = map.stitches.iter().filter(|s| s.wale >= 20).count();
        assert!(soft_right * 4 > right * 2, "{soft_right}/{right}");
        // Deterministic.
        let (again, report2) = run(&sheet, &levels, SeamMode::Mst);
        assert_eq!(map, again);
        assert_eq!(report, report2);
    }

    #[test]
    fn mst_seams_run_only_along_the_tree_paths() {
        let sheet = SyntheticSheet::new(&triple_peak_heights(60, 40.0, 1.0), 1.25, 1.0);
        let levels = vec![2u8; sheet.map.stitches.len()];
        let topo = Topology::build(&sheet.map, &sheet.mesh).unwrap();
        let (region_of, regions) = segment(&topo, &levels);
        let boundary = boundary_vertices(&topo, &region_of, sheet.mesh.vertices.len());
        let lib = lib();
        let p = lib.for_level(2).unwrap();
        let size = TileSize {
            rows: p.rows() as i64,
            cols: p.cols() as i64,
        };
        let n = sheet.map.stitches.len();
        let mut cut = vec![false; topo.edge_vertices.len()];
        let mut scratch = seams::Scratch::new(sheet.mesh.vertices.len());
        let st = &sheet.map.stitches;
        let summary = seams::plan_cuts(
            &topo,
            st,
            &region_of,
            0,
            &regions[0],
            &boundary,
            size,
            &mut scratch,
            &mut cut,
        );
        assert!(summary.singular_vertices > 0 && summary.cut_edges > 0);
        let (mut coords, mut assigned) = (vec![[0u32; 2]; n], vec![false; n]);
        flood::flood_region(
            &topo,
            st,
            &region_of,
            0,
            &regions[0],
            size,
            Some(&cut),
            &mut coords,
            &mut assigned,
        );
        assert!(assigned.iter().all(|&a| a));
        let mut seam = Vec::new();
        flood::measure_seam(
            &topo,
            st,
            &region_of,
            0,
            &regions[0],
            size,
            &coords,
            Some(&mut seam),
        );
        assert!(!seam.is_empty());
        for [a, b] in seam {
            let e = topo
                .edges_at(a as usize)
                .iter()
                .find(|&&e| topo.other_end(e as usize, a) == b)
                .copied()
                .unwrap();
            assert!(cut[e as usize], "seam edge {a}-{b} is not on an MST path");
        }
    }

    #[test]
    fn apex_pairs_are_singular_only_when_the_tile_has_no_row_period_of_two() {
        // One strip gets two more samples than its neighbours: an apex pair, whose tip vertex
        // adds two rows going around it.
        let sheet = SyntheticSheet::new(&[10.0, 10.0, 12.0, 12.0], 1.25, 1.0);
        let topo = Topology::build(&sheet.map, &sheet.mesh).unwrap();
        let st = &sheet.map.stitches;
        let holonomies: Vec<(i64, i64)> = (0..sheet.mesh.vertices.len() as u32)
            .filter_map(|v| seams::holonomy(&topo, st, v))
            .filter(|&h| h != (0, 0))
            .collect();
        assert_eq!(holonomies.len(), 1, "{holonomies:?}");
        assert_eq!(holonomies[0].0.abs(), 2);
        assert_eq!(holonomies[0].1, 0);
        let two = TileSize { rows: 2, cols: 3 };
        let three = TileSize { rows: 3, cols: 3 };
        assert!(two.is_trivial(holonomies[0]));
        assert!(!three.is_trivial(holonomies[0]));
    }

    #[test]
    fn bad_inputs_are_rejected() {
        let sheet = SyntheticSheet::new(&[6.0; 4], 1.25, 1.0);
        let n = sheet.map.stitches.len();
        let mut map = sheet.map.clone();
        let opts = TilingOptions::default();
        let err = tile(
            &mut map,
            &sheet.mesh,
            &vec![0; n - 1],
            &lib(),
            &opts,
            &NoProgress,
        )
        .unwrap_err();
        assert!(matches!(err, TilingError::LevelCount { .. }));
        let one = PatternLibrary {
            source_name: "one".into(),
            patterns: vec![lib().for_level(0).unwrap().clone()],
        };
        let mut levels = vec![0u8; n];
        levels[3] = 2;
        let err = tile(&mut map, &sheet.mesh, &levels, &one, &opts, &NoProgress).unwrap_err();
        assert!(
            matches!(
                err,
                TilingError::Pattern(PatternError::NoPatternForLevel { level: 2, .. })
            ),
            "{err}"
        );
        map.stitches[5].vertices[1] = 10_000;
        let err = tile(
            &mut map,
            &sheet.mesh,
            &vec![0; n],
            &lib(),
            &opts,
            &NoProgress,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            TilingError::VertexOutOfRange {
                stitch: 5,
                vertex: 10_000,
                ..
            }
        ));
        map.stitches[5].vertices.truncate(2);
        let err = tile(
            &mut map,
            &sheet.mesh,
            &vec![0; n],
            &lib(),
            &opts,
            &NoProgress,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            TilingError::DegenerateStitch { stitch: 5, .. }
        ));
    }
}

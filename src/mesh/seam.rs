//! Opening a garment with several boundary loops (a tube: a sleeve, a legging) into one piece
//! that can be knitted flat, by cutting along seams that join the loops.
//!
//! The paper knits tubes as panels with a cutting line (§6.3: the sock has one at the back); the
//! seam is sewn closed afterwards, and the simulation of the worn garment runs on the tube with
//! the seam closed. Cutting only appends vertices, so triangle `t` of the opened garment is
//! triangle `t` of the worn one: per-triangle data (material levels, frames) carries over.

use serde::Serialize;

use super::path::{path_length, shortest_edge_path};
use super::{cut_across, Adjacency, MeshError, TriMesh};

/// How the seams are chosen (`[garment] cut` of `design.toml`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SeamSpec {
    /// The shortest edge path from the lowest-numbered boundary loop to the nearest other loop,
    /// repeated until one loop is left (one seam per extra loop).
    Auto,
    /// Vertex chains given by the designer (indices of the garment as given), in cutting order.
    Chains(Vec<Vec<u32>>),
}

/// One seam of an opened garment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Seam {
    /// The seam's vertices in the garment as given (worn), from one loop to the other.
    pub path: Vec<u32>,
    /// Length along the surface (mm).
    pub length_mm: f64,
    /// The two sides of the seam in the opened mesh (vertex indices aligned with `path`).
    #[serde(skip)]
    pub sides: [Vec<u32>; 2],
}

/// A garment opened along its seams.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenedGarment {
    /// The opened garment: one boundary loop (when the input's genus is 0).
    pub mesh: TriMesh,
    /// For each vertex of `mesh`, the vertex of the input it was copied from.
    pub origin: Vec<u32>,
    pub seams: Vec<Seam>,
}

/// Cuts `mesh` (a checked manifold with one connected component) open along seams so that its
/// boundary loops become one. A mesh that already has one loop is returned unchanged by
/// `Auto`; a closed surface (no loop) is refused.
pub fn open_along_seams(mesh: &TriMesh, spec: &SeamSpec) -> Result<OpenedGarment, MeshError> {
    let adjacency = Adjacency::new(mesh)?;
    let loops = adjacency.boundary_loops(mesh).len();
    if loops == 0 {
        return Err(MeshError::ClosedSurface);
    }
    let chains: Vec<Vec<u32>> = match spec {
        SeamSpec::Chains(chains) => {
            if chains.len() != loops - 1 {
                return Err(MeshError::SeamCount {
                    loops,
                    chains: chains.len(),
                    needed: loops - 1,
                });
            }
            let mut owner = vec![usize::MAX; mesh.vertex_count()];
            for (c, chain) in chains.iter().enumerate() {
                for &v in chain {
                    let Some(slot) = owner.get_mut(v as usize) else {
                        continue; // cut_across names the missing vertex
                    };
                    if *slot != usize::MAX && *slot != c {
                        return Err(MeshError::InvalidSeam {
                            reason: format!(
                                "vertex {v} is on chains {} and {}; chains must not touch",
                                *slot + 1,
                                c + 1
                            ),
                        });
                    }
                    *slot = c;
                }
            }
            chains.clone()
        }
        SeamSpec::Auto => Vec::new(),
    };
    let mut current = mesh.clone();
    let mut adjacency = adjacency;
    let mut origin: Vec<u32> = (0..mesh.vertex_count() as u32).collect();
    let mut seams = Vec::new();
    let mut next_chain = 0;
    loop {
        let loops = adjacency.boundary_loops(&current);
        if loops.len() <= 1 {
            break;
        }
        let path = match spec {
            SeamSpec::Chains(_) => {
                let Some(chain) = chains.get(next_chain) else {
                    break;
                };
                next_chain += 1;
                chain.clone()
            }
            SeamSpec::Auto => auto_seam(&current, &adjacency, &loops)?,
        };
        let cut = cut_across(&current, &adjacency, &path)?;
        let length_mm = path_length(&current, &path);
        let first_copy = current.vertex_count() as u32;
        let copies: Vec<u32> = (first_copy..first_copy + path.len() as u32).collect();
        let worn_path = path.iter().map(|&v| origin[v as usize]).collect();
        origin = cut.origin.iter().map(|&o| origin[o as usize]).collect();
        current = cut.mesh;
        adjacency = Adjacency::new(&current)?;
        seams.push(Seam {
            path: worn_path,
            length_mm,
            sides: [path, copies],
        });
    }
    Ok(OpenedGarment {
        mesh: current,
        origin,
        seams,
    })
}

/// A boundary segment of a surface, and whether it lies on a seam.
pub type Segment = (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>, bool);

/// The edges among `edges` (pairs of indices into `points`) whose both ends are nearer to a seam
/// segment than to any other segment of `boundary` — e.g. the stitch-mesh boundary edges along a
/// garment seam (the stitch mesh's boundary follows the surface's, a little inside it).
pub fn edges_nearest_seam(
    points: &[nalgebra::Vector3<f64>],
    edges: impl IntoIterator<Item = [u32; 2]>,
    boundary: &[Segment],
) -> Vec<[u32; 2]> {
    let distance = |p: &nalgebra::Vector3<f64>, (a, b, _): &Segment| {
        let ab = b - a;
        let t = if ab.norm_squared() > 0.0 {
            ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (a + ab * t - p).norm()
    };
    let on_seam = |p: &nalgebra::Vector3<f64>| {
        boundary
            .iter()
            .map(|s| (distance(p, s), s.2))
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .is_some_and(|(_, seam)| seam)
    };
    edges
        .into_iter()
        .filter(
            |&[a, b]| match (points.get(a as usize), points.get(b as usize)) {
                (Some(pa), Some(pb)) => on_seam(pa) && on_seam(pb),
                _ => false,
            },
        )
        .collect()
}

/// The shortest edge path from the first boundary loop (the one with the smallest vertex) to any
/// other loop, through interior vertices only.
fn auto_seam(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    loops: &[Vec<u32>],
) -> Result<Vec<u32>, MeshError> {
    let mut loop_of = vec![usize::MAX; mesh.vertex_count()];
    for (l, cycle) in loops.iter().enumerate() {
        for &v in cycle {
            loop_of[v as usize] = l;
        }
    }
    let boundary = adjacency.boundary_vertices(mesh.vertex_count());
    shortest_edge_path(
        mesh,
        adjacency,
        &loops[0],
        |v| loop_of[v as usize] != usize::MAX && loop_of[v as usize] != 0,
        |v| !boundary[v as usize],
    )
    .ok_or_else(|| MeshError::InvalidSeam {
        reason: "no chain of edges through interior vertices joins the boundary loops (are they separate pieces?)".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::check_topology;
    use crate::mesh::shapes::{Sheet, Sleeve};

    /// The default sleeve with its seam welded: a tube with two boundary loops.
    pub(crate) fn tube() -> TriMesh {
        let mut tube = Sleeve::default().build().expect("valid");
        let nu = tube
            .positions
            .iter()
            .skip(1)
            .position(|p| (p - tube.positions[0]).norm() < 1e-9)
            .expect("seam duplicate exists")
            + 1;
        for tri in &mut tube.triangles {
            for v in tri.iter_mut() {
                if (*v as usize + 1) % (nu + 1) == 0 {
                    *v -= nu as u32;
                }
            }
        }
        tube
    }

    #[test]
    fn auto_opens_a_tube_along_its_shortest_seam() {
        let tube = tube();
        let before = check_topology(&tube).expect("clean");
        assert_eq!((before.boundary_loops, before.genus), (2, 0));
        let opened = open_along_seams(&tube, &SeamSpec::Auto).expect("opens");
        assert!(check_topology(&opened.mesh).expect("clean").is_disk());
        assert_eq!(opened.seams.len(), 1);
        let seam = &opened.seams[0];
        // The sleeve is 400 mm long (slant a little more): the seam runs straight along it.
        assert!(
            seam.length_mm > 400.0 && seam.length_mm < 401.0,
            "{}",
            seam.length_mm
        );
        assert_eq!(
            opened.mesh.vertex_count(),
            tube.vertex_count() + seam.path.len()
        );
        assert_eq!(opened.mesh.triangles.len(), tube.triangles.len());
        assert!((opened.mesh.area() - tube.area()).abs() < 1e-6);
        for (&a, &b) in seam.sides[0].iter().zip(&seam.sides[1]) {
            assert_eq!(opened.origin[a as usize], opened.origin[b as usize]);
        }
        assert_eq!(
            open_along_seams(&tube, &SeamSpec::Auto).expect("opens"),
            opened
        );
        // The same chain given by hand gives the same result.
        let by_hand =
            open_along_seams(&tube, &SeamSpec::Chains(vec![seam.path.clone()])).expect("opens");
        assert_eq!(by_hand, opened);
    }

    #[test]
    fn bad_chains_are_refused() {
        let tube = tube();
        let adj = Adjacency::new(&tube).expect("manifold");
        let loops = adj.boundary_loops(&tube);
        let opened = open_along_seams(&tube, &SeamSpec::Auto).expect("opens");
        let good = opened.seams[0].path.clone();
        // Both ends on the same loop.
        let same = vec![loops[0][0], loops[0][1]];
        let short = good[..good.len() - 1].to_vec();
        for (chains, want) in [
            (vec![same], "same boundary loop"),
            (vec![short], "not on a boundary loop"),
            (vec![vec![good[0]]], "at least 2"),
            (vec![vec![good[0], good[good.len() - 1]]], "share no edge"),
            (vec![vec![good[0], 999_999]], "does not exist"),
        ] {
            let err =
                open_along_seams(&tube, &SeamSpec::Chains(chains.clone())).expect_err("refused");
            assert!(
                matches!(err, MeshError::InvalidSeam { .. }) && err.to_string().contains(want),
                "{chains:?}: {err}"
            );
            assert!(err
                .to_string()
                .starts_with("the cut chain does not join two boundary loops"));
        }
        let err = open_along_seams(&tube, &SeamSpec::Chains(vec![])).expect_err("refused");
        assert!(
            matches!(
                err,
                MeshError::SeamCount {
                    loops: 2,
                    chains: 0,
                    needed: 1
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn a_sheet_with_two_holes_gets_two_seams() {
        let mut sheet = Sheet {
            width_mm: 20.0,
            height_mm: 10.0,
            edge_mm: 1.0,
        }
        .build()
        .expect("valid");
        let holes = [
            nalgebra::Vector3::new(5.0, 5.0, 0.0),
            nalgebra::Vector3::new(15.0, 5.0, 0.0),
        ];
        let keep: Vec<[u32; 3]> = (0..sheet.triangle_count())
            .filter(|&t| {
                let [a, b, c] = sheet.corners(t);
                let centre = (a + b + c) / 3.0;
                holes.iter().all(|h| (centre - h).norm() > 1.6)
            })
            .map(|t| sheet.triangles[t])
            .collect();
        sheet.triangles = keep;
        assert_eq!(check_topology(&sheet).expect("clean").boundary_loops, 3);
        let opened = open_along_seams(&sheet, &SeamSpec::Auto).expect("opens");
        assert_eq!(opened.seams.len(), 2);
        assert!(check_topology(&opened.mesh).expect("clean").is_disk());
        let err = open_along_seams(
            &sheet,
            &SeamSpec::Chains(vec![opened.seams[0].path.clone()]),
        )
        .expect_err("one chain is not enough");
        assert!(
            matches!(
                err,
                MeshError::SeamCount {
                    loops: 3,
                    chains: 1,
                    needed: 2
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn a_disk_needs_no_seam_and_a_closed_surface_is_refused() {
        let sheet = Sheet::default().build().expect("valid");
        let opened = open_along_seams(&sheet, &SeamSpec::Auto).expect("nothing to do");
        assert!(opened.seams.is_empty());
        assert_eq!(opened.mesh, sheet);
        // A tetrahedron: closed.
        let tet = TriMesh::new(
            vec![
                nalgebra::Vector3::new(0.0, 0.0, 0.0),
                nalgebra::Vector3::new(1.0, 0.0, 0.0),
                nalgebra::Vector3::new(0.0, 1.0, 0.0),
                nalgebra::Vector3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        );
        assert!(matches!(
            open_along_seams(&tet, &SeamSpec::Auto),
            Err(MeshError::ClosedSurface)
        ));
    }
}

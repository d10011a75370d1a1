//! The sparse symmetric positive-definite Newton system and its Cholesky solve (faer).
//!
//! Unknowns are the garment vertex positions, three per vertex, vertex-major. The sparsity
//! pattern (3×3 blocks for every pair of vertices sharing a triangle or a bending stencil) never
//! changes, so it is built once, the symbolic factorisation (fill-reducing ordering, elimination
//! tree, supernodes) is done once, and each Newton iteration only refills the values and redoes
//! the numeric factorisation into the same buffers. Only the upper triangle is stored.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::prelude::*;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Par, Side};
use nalgebra::Matrix3;

/// A block index of the pattern: the block (row vertex i, column vertex j) with i ≤ j.
pub type BlockId = u32;
/// No block (the lower triangle of an element pair, stored through its transpose).
pub const NO_BLOCK: BlockId = u32::MAX;

/// The Newton matrix in compressed sparse columns (upper triangle) with its factorisation.
pub struct NewtonSystem {
    dofs: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    pub values: Vec<f64>,
    /// For each block: the value offset of its first row in each of its three columns.
    block_offsets: Vec<[u32; 3]>,
    /// Whether the block is diagonal (only its upper triangle is stored).
    block_diagonal: Vec<bool>,
    /// Sorted neighbour lists (i ≤ j) per column vertex j, to look blocks up at setup.
    neighbours: Vec<Vec<u32>>,
    /// First block id of each column vertex.
    first_block: Vec<u32>,
    symbolic: SymbolicCholesky<usize>,
    factor: Vec<f64>,
    scratch: MemBuffer,
}

impl NewtonSystem {
    /// Build the pattern for `vertex_count` vertices whose coupled pairs are `pairs` (any
    /// order, duplicates allowed; the diagonal is always present) and factor it symbolically.
    // The column c within a block both indexes its offsets and sets how many rows a diagonal
    // block stores in that column.
    #[allow(clippy::needless_range_loop)]
    pub fn new(vertex_count: usize, pairs: &[(u32, u32)]) -> Result<NewtonSystem, String> {
        let mut neighbours: Vec<Vec<u32>> = (0..vertex_count as u32).map(|j| vec![j]).collect();
        for &(a, b) in pairs {
            let (i, j) = (a.min(b), a.max(b));
            neighbours[j as usize].push(i);
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        let dofs = 3 * vertex_count;
        let mut col_ptr = Vec::with_capacity(dofs + 1);
        let mut row_idx = Vec::new();
        let mut block_offsets = Vec::new();
        let mut block_diagonal = Vec::new();
        let mut first_block = Vec::with_capacity(vertex_count);
        col_ptr.push(0usize);
        for (j, list) in neighbours.iter().enumerate() {
            first_block.push(block_offsets.len() as u32);
            let base = block_offsets.len();
            for &i in list {
                block_offsets.push([0u32; 3]);
                block_diagonal.push(i as usize == j);
            }
            for c in 0..3 {
                for (k, &i) in list.iter().enumerate() {
                    block_offsets[base + k][c] = u32::try_from(row_idx.len()).map_err(|_| {
                        "the Newton matrix has more than 4 billion entries".to_string()
                    })?;
                    let rows = if i as usize == j { c + 1 } else { 3 };
                    for r in 0..rows {
                        row_idx.push(3 * i as usize + r);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let pattern = SymbolicSparseColMatRef::new_checked(dofs, dofs, &col_ptr, None, &row_idx);
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Upper,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| format!("symbolic Cholesky factorisation failed: {e:?}"))?;
        let factor = vec![0.0; symbolic.len_val()];
        let scratch = MemBuffer::try_new(
            symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq)),
        )
        .map_err(|_| "out of memory for the Cholesky workspace".to_string())?;
        let values = vec![0.0; row_idx.len()];
        Ok(NewtonSystem {
            dofs,
            col_ptr,
            row_idx,
            values,
            block_offsets,
            block_diagonal,
            neighbours,
            first_block,
            symbolic,
            factor,
            scratch,
        })
    }

    /// The block of vertices (a, b) in the stored (upper) triangle: `Some` when a ≤ b.
    pub fn block(&self, a: u32, b: u32) -> BlockId {
        if a > b {
            return NO_BLOCK;
        }
        let list = &self.neighbours[b as usize];
        match list.binary_search(&a) {
            Ok(k) => self.first_block[b as usize] + k as u32,
            Err(_) => NO_BLOCK,
        }
    }

    pub fn clear(&mut self) {
        self.values.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Add the 3×3 block `m` (rows of the block's row vertex, columns of its column vertex).
    #[inline]
    pub fn add_block(&mut self, id: BlockId, m: &Matrix3<f64>) {
        let offsets = self.block_offsets[id as usize];
        if self.block_diagonal[id as usize] {
            for c in 0..3 {
                let o = offsets[c] as usize;
                for r in 0..=c {
                    self.values[o + r] += m[(r, c)];
                }
            }
        } else {
            for c in 0..3 {
                let o = offsets[c] as usize;
                for r in 0..3 {
                    self.values[o + r] += m[(r, c)];
                }
            }
        }
    }

    /// Replace the rows and columns of the coordinates flagged in `fixed` by the identity.
    pub fn fix_dofs(&mut self, fixed: &[bool]) {
        for col in 0..self.dofs {
            for k in self.col_ptr[col]..self.col_ptr[col + 1] {
                let row = self.row_idx[k];
                if fixed[row] || fixed[col] {
                    self.values[k] = if row == col { 1.0 } else { 0.0 };
                }
            }
        }
    }

    /// Factor the current values and solve A x = rhs in place.
    pub fn factor_and_solve(&mut self, rhs: &mut [f64]) -> Result<(), String> {
        let pattern = SymbolicSparseColMatRef::new_checked(
            self.dofs,
            self.dofs,
            &self.col_ptr,
            None,
            &self.row_idx,
        );
        let matrix = SparseColMatRef::new(pattern, &self.values);
        let mut stack = MemStack::new(&mut self.scratch);
        let llt = self
            .symbolic
            .factorize_numeric_llt::<f64>(
                &mut self.factor,
                matrix,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                stack.rb_mut(),
                Default::default(),
            )
            .map_err(|e| format!("{e:?}"))?;
        let llt: LltRef<'_, usize, f64> = llt;
        let rhs_mat = faer::MatMut::from_column_major_slice_mut(rhs, self.dofs, 1);
        llt.solve_in_place_with_conj(Conj::No, rhs_mat, Par::Seq, stack);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_block_system() {
        // Three vertices in a chain: blocks (0,0),(1,1),(2,2),(0,1),(1,2).
        let mut sys = NewtonSystem::new(3, &[(1, 0), (1, 2)]).expect("pattern");
        assert_eq!(sys.block(0, 2), NO_BLOCK);
        let d = Matrix3::new(4.0, 1.0, 0.0, 1.0, 5.0, 0.5, 0.0, 0.5, 6.0);
        let o = Matrix3::new(-1.0, 0.2, 0.0, 0.1, -1.0, 0.0, 0.0, 0.3, -1.0);
        for v in 0..3 {
            let id = sys.block(v, v);
            sys.add_block(id, &d);
        }
        sys.add_block(sys.block(0, 1), &o);
        sys.add_block(sys.block(1, 2), &o);
        // Dense reference.
        let mut dense = nalgebra::DMatrix::<f64>::zeros(9, 9);
        for v in 0..3 {
            dense.view_mut((3 * v, 3 * v), (3, 3)).copy_from(&d);
        }
        for (i, j) in [(0, 1), (1, 2)] {
            dense.view_mut((3 * i, 3 * j), (3, 3)).copy_from(&o);
            dense
                .view_mut((3 * j, 3 * i), (3, 3))
                .copy_from(&o.transpose());
        }
        let b: Vec<f64> = (0..9).map(|k| (k as f64 * 0.7).sin()).collect();
        let mut x = b.clone();
        sys.factor_and_solve(&mut x).expect("SPD");
        let r = &dense * nalgebra::DVector::from_vec(x) - nalgebra::DVector::from_vec(b);
        assert!(r.norm() < 1e-12, "residual {}", r.norm());
    }
}

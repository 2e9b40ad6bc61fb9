//! Dense factorisations: the one home of the crate's Cholesky and LU
//! solves, on faer 0.24 (`faer::linalg::cholesky::llt` and
//! `faer::linalg::lu::partial_pivoting`), sequential (`Par::Seq`: the
//! callers already run one per worker thread).
//!
//! Each factorisation is a workspace made once for the largest size it will
//! see (sizes are not known at compile time: imported `.osim` models, the
//! LMM's fixed effects) and reused: its matrix storage and faer's scratch
//! (`MemBuffer`, sized by faer's own `*_scratch` queries) are allocated in
//! `new`, so factorising and solving in a hot loop does not allocate.
//!
//! Storage is column-major, as faer's and nalgebra's. For the symmetric
//! matrices a [`Cholesky`] takes, row-major and column-major are the same
//! array, and only the lower triangle is read.
//!
//! Users: the estimator's Levenberg-Marquardt step (`estimator::solver`),
//! the mass-matrix solve of forward dynamics (`dynamics::rigid`), the ROS2
//! integrator's `I - gamma h J` (`dynamics::rosenbrock`) and the mixed
//! model's `X' H^-1 X` (`stats::lmm`). nalgebra's decompositions stay where
//! they were measured no slower (the contact fit's small least squares).

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::lu::partial_pivoting as partial_lu;
use faer::perm::PermRef;
use faer::{MatMut, MatRef, Par};

/// A matrix a factorisation could not take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FactorError {
    /// Cholesky: the pivot of this row/column (0-based) is not positive and
    /// finite, so the matrix is not (numerically) positive definite.
    #[error("matrix is not positive definite (pivot {pivot})")]
    NotPositiveDefinite {
        /// Row/column of the failed pivot.
        pivot: usize,
    },
    /// LU: the pivot of this column is zero or not finite (singular matrix).
    #[error("matrix is singular (pivot {pivot})")]
    Singular {
        /// Column of the failed pivot.
        pivot: usize,
    },
}

/// What both factorisations hold: the matrix (then its factor) in the
/// leading `dim * dim` entries of `storage`, column-major, and faer's
/// scratch, both allocated for `capacity`.
struct Workspace {
    capacity: usize,
    dim: usize,
    factored: bool,
    storage: Vec<f64>,
    scratch_req: StackReq,
    scratch: MemBuffer,
}

impl Workspace {
    fn new(capacity: usize, scratch_req: StackReq) -> Workspace {
        Workspace {
            capacity,
            dim: 0,
            factored: false,
            storage: vec![0.0; capacity * capacity],
            scratch_req,
            scratch: MemBuffer::new(scratch_req),
        }
    }

    fn matrix_mut(&mut self, n: usize, what: &str) -> &mut [f64] {
        assert!(n <= self.capacity, "{what} workspace of {} asked for {n}", self.capacity);
        self.dim = n;
        self.factored = false;
        &mut self.storage[..n * n]
    }

    /// Diagonal entry j of the n x n matrix in storage.
    fn diagonal(&self, j: usize) -> f64 {
        self.storage[j + self.dim * j]
    }

    /// The first diagonal index for which `bad` holds.
    fn first_bad_pivot(&self, bad: impl Fn(f64) -> bool) -> Option<usize> {
        (0..self.dim).find(|&j| bad(self.diagonal(j)))
    }
}

impl Clone for Workspace {
    /// A fresh scratch of the same size, the same matrix.
    fn clone(&self) -> Self {
        Workspace {
            capacity: self.capacity,
            dim: self.dim,
            factored: self.factored,
            storage: self.storage.clone(),
            scratch_req: self.scratch_req,
            scratch: MemBuffer::new(self.scratch_req),
        }
    }
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workspace")
            .field("capacity", &self.capacity)
            .field("dim", &self.dim)
            .field("factored", &self.factored)
            .finish_non_exhaustive()
    }
}

/// Cholesky factorisation `A = L L^T` of symmetric positive definite
/// matrices of any size up to `capacity`, with its storage and scratch.
/// Use: write A into [`Cholesky::matrix_mut`], [`Cholesky::factor`], then
/// [`Cholesky::solve_in_place`] as often as needed.
#[derive(Debug, Clone)]
pub struct Cholesky {
    ws: Workspace,
}

impl Cholesky {
    /// A workspace for matrices up to `capacity` x `capacity`.
    pub fn new(capacity: usize) -> Cholesky {
        let par = Par::Seq;
        let req = StackReq::any_of(&[
            llt::factor::cholesky_in_place_scratch::<f64>(capacity, par, Default::default()),
            llt::solve::solve_in_place_scratch::<f64>(capacity, 1, par),
        ]);
        Cholesky { ws: Workspace::new(capacity, req) }
    }

    /// Largest size this workspace takes.
    pub fn capacity(&self) -> usize {
        self.ws.capacity
    }

    /// The `n x n` matrix to factorise, column-major (entry (i, j) at
    /// `i + n j`; only the lower triangle, i >= j, is read). Clears the
    /// previous factor. Panics if `n` exceeds the capacity (a caller's bug:
    /// workspaces are made for their model).
    pub fn matrix_mut(&mut self, n: usize) -> &mut [f64] {
        self.ws.matrix_mut(n, "Cholesky")
    }

    /// Factorises the matrix written into [`Cholesky::matrix_mut`] in place.
    pub fn factor(&mut self) -> Result<(), FactorError> {
        let n = self.ws.dim;
        let a = MatMut::from_column_major_slice_mut(&mut self.ws.storage[..n * n], n, n);
        let result = llt::factor::cholesky_in_place(
            a,
            Default::default(),
            Par::Seq,
            MemStack::new(&mut self.ws.scratch),
            Default::default(),
        );
        if let Err(llt::factor::LltError::NonPositivePivot { index }) = result {
            return Err(FactorError::NotPositiveDefinite { pivot: index });
        }
        // faer rejects pivots <= 0; a NaN pivot passes that test, so check
        // the factor's diagonal too (what the hand-written solvers did).
        if let Some(pivot) = self.ws.first_bad_pivot(|l| !(l > 0.0 && l.is_finite())) {
            return Err(FactorError::NotPositiveDefinite { pivot });
        }
        self.ws.factored = true;
        Ok(())
    }

    /// Solves `A x = b` in place on `b` (length n) with the last factor.
    /// Panics without a successful [`Cholesky::factor`] or on a length
    /// mismatch (callers' bugs).
    pub fn solve_in_place(&mut self, b: &mut [f64]) {
        assert!(self.ws.factored, "Cholesky::solve_in_place before a successful factor");
        let n = self.ws.dim;
        let l = MatRef::from_column_major_slice(&self.ws.storage[..n * n], n, n);
        let rhs = MatMut::from_column_major_slice_mut(b, n, 1);
        llt::solve::solve_in_place(l, rhs, Par::Seq, MemStack::new(&mut self.ws.scratch));
    }

    /// Diagonal entry j of the factor L (after [`Cholesky::factor`]):
    /// ln det A = 2 sum_j ln L_jj.
    pub fn factor_diagonal(&self, j: usize) -> f64 {
        self.ws.diagonal(j)
    }
}

/// LU factorisation with partial pivoting `P A = L U` of square matrices of
/// any size up to `capacity`, with its storage, permutation and scratch.
/// Use: write A into [`Lu::matrix_mut`], [`Lu::factor`], then
/// [`Lu::solve_in_place`].
#[derive(Debug, Clone)]
pub struct Lu {
    ws: Workspace,
    row_perm: Vec<usize>,
    row_perm_inverse: Vec<usize>,
}

impl Lu {
    /// A workspace for matrices up to `capacity` x `capacity`.
    pub fn new(capacity: usize) -> Lu {
        let par = Par::Seq;
        let req = StackReq::any_of(&[
            partial_lu::factor::lu_in_place_scratch::<usize, f64>(capacity, capacity, par, Default::default()),
            partial_lu::solve::solve_in_place_scratch::<usize, f64>(capacity, 1, par),
        ]);
        Lu {
            ws: Workspace::new(capacity, req),
            row_perm: (0..capacity).collect(),
            row_perm_inverse: (0..capacity).collect(),
        }
    }

    /// The `n x n` matrix to factorise, column-major (entry (i, j) at
    /// `i + n j`). Clears the previous factor. Panics if `n` exceeds the
    /// capacity.
    pub fn matrix_mut(&mut self, n: usize) -> &mut [f64] {
        self.ws.matrix_mut(n, "LU")
    }

    /// Factorises the matrix written into [`Lu::matrix_mut`] in place.
    pub fn factor(&mut self) -> Result<(), FactorError> {
        let n = self.ws.dim;
        let a = MatMut::from_column_major_slice_mut(&mut self.ws.storage[..n * n], n, n);
        partial_lu::factor::lu_in_place(
            a,
            &mut self.row_perm[..n],
            &mut self.row_perm_inverse[..n],
            Par::Seq,
            MemStack::new(&mut self.ws.scratch),
            Default::default(),
        );
        // With partial pivoting |U_jj| is the largest remaining entry of
        // column j: zero or not finite means singular (or overflowed).
        if let Some(pivot) = self.ws.first_bad_pivot(|u| !(u != 0.0 && u.is_finite())) {
            return Err(FactorError::Singular { pivot });
        }
        self.ws.factored = true;
        Ok(())
    }

    /// Solves `A x = b` in place on `b` (length n) with the last factor.
    /// Panics without a successful [`Lu::factor`] or on a length mismatch.
    pub fn solve_in_place(&mut self, b: &mut [f64]) {
        assert!(self.ws.factored, "Lu::solve_in_place before a successful factor");
        let n = self.ws.dim;
        let lu = MatRef::from_column_major_slice(&self.ws.storage[..n * n], n, n);
        let perm = PermRef::new_checked(&self.row_perm[..n], &self.row_perm_inverse[..n], n);
        let rhs = MatMut::from_column_major_slice_mut(b, n, 1);
        // L and U share the storage: the solves read only their triangles
        // (L's unit diagonal is implied).
        partial_lu::solve::solve_in_place(lu, lu, perm, rhs, Par::Seq, MemStack::new(&mut self.ws.scratch));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Column-major product A x for an n x n matrix.
    fn times(a: &[f64], n: usize, x: &[f64]) -> Vec<f64> {
        (0..n).map(|i| (0..n).map(|j| a[i + n * j] * x[j]).sum()).collect()
    }

    #[test]
    fn cholesky_solves_a_small_spd_system_exactly() {
        // A = L L^T with L = [[2,0,0],[1,2,0],[0.3,0.35,1.6]]: pivots 2, 2, 1.6.
        let a0 = [4.0, 2.0, 0.6, 2.0, 5.0, 1.0, 0.6, 1.0, 3.0];
        let x = [1.0, -2.0, 0.5];
        let mut b = times(&a0, 3, &x);
        let mut c = Cholesky::new(5);
        c.matrix_mut(3).copy_from_slice(&a0);
        c.factor().unwrap();
        assert!((c.factor_diagonal(0) - 2.0).abs() < 1e-15);
        assert!((c.factor_diagonal(1) - 2.0).abs() < 1e-15);
        c.solve_in_place(&mut b);
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-14, "{b:?}");
        }
    }

    #[test]
    fn cholesky_refuses_indefinite_and_nan_matrices() {
        let mut c = Cholesky::new(2);
        c.matrix_mut(2).copy_from_slice(&[1.0, 2.0, 2.0, 1.0]);
        assert_eq!(c.factor(), Err(FactorError::NotPositiveDefinite { pivot: 1 }));
        c.matrix_mut(2).copy_from_slice(&[f64::NAN, 0.0, 0.0, 1.0]);
        assert!(c.factor().is_err());
        c.matrix_mut(2).copy_from_slice(&[-1.0, 0.0, 0.0, 1.0]);
        assert_eq!(c.factor(), Err(FactorError::NotPositiveDefinite { pivot: 0 }));
    }

    #[test]
    fn lu_solves_a_system_that_needs_pivoting() {
        // Row-major [[0,2,1],[1,1,0],[3,0,1]]: a zero first pivot.
        let row_major = [0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0];
        let mut a0 = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                a0[i + 3 * j] = row_major[i * 3 + j];
            }
        }
        let x = [1.0, -2.0, 0.5];
        let mut b = times(&a0, 3, &x);
        let mut lu = Lu::new(4);
        lu.matrix_mut(3).copy_from_slice(&a0);
        lu.factor().unwrap();
        lu.solve_in_place(&mut b);
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-14, "{b:?}");
        }
        lu.matrix_mut(2).copy_from_slice(&[1.0, 2.0, 2.0, 4.0]);
        assert_eq!(lu.factor(), Err(FactorError::Singular { pivot: 1 }));
    }

    #[test]
    fn smaller_problems_reuse_a_larger_workspace() {
        let mut c = Cholesky::new(6);
        for n in [6usize, 1, 4] {
            // diagonally dominant SPD: a_ij = 1/(1+|i-j|), a_ii = n + 1
            let a: Vec<f64> = (0..n * n)
                .map(|k| {
                    let (i, j) = (k % n, k / n);
                    if i == j { n as f64 + 1.0 } else { 1.0 / (1.0 + i.abs_diff(j) as f64) }
                })
                .collect();
            let x: Vec<f64> = (0..n).map(|i| i as f64 - 1.5).collect();
            let mut b = times(&a, n, &x);
            c.matrix_mut(n).copy_from_slice(&a);
            c.factor().unwrap();
            c.solve_in_place(&mut b);
            for i in 0..n {
                assert!((b[i] - x[i]).abs() < 1e-13);
            }
        }
    }
}

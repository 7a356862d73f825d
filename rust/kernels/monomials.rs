//! Index tables of the distinct monomials of degree 2–4 in `n` variables, the storage order of
//! the moment sums.
// Monomial loops index several per-channel arrays with the same index.
#![allow(clippy::needless_range_loop)]

/// Index tables of the distinct monomials of degree 2–4 in `n` variables (sorted indices).
#[derive(Clone, Debug)]
pub struct Monomials {
    pub n: usize,
    /// `(i, j)`, `i ≤ j`, lexicographic.
    pub pairs: Vec<[usize; 2]>,
    /// `n × n` table: position of the sorted pair in `pairs`.
    pair_index: Vec<usize>,
    /// `(pair(i, j), k)` for `i ≤ j ≤ k`.
    pub triples: Vec<(usize, usize)>,
    /// `n³` table: position of the sorted triple in `triples`.
    triple_index: Vec<usize>,
    /// `(i, j, k, l)`, `i ≤ j ≤ k ≤ l`.
    pub quads: Vec<[usize; 4]>,
    /// `(pair(i, j), pair(k, l))` of each quad.
    pub quad_pairs: Vec<(usize, usize)>,
}

#[cfg(test)]
/// Number of distinct monomials of degree `d` in `n` variables, `C(n + d − 1, d)`.
pub fn monomial_count(n: usize, d: usize) -> usize {
    (0..d).fold(1usize, |acc, k| acc * (n + k) / (k + 1))
}

impl Monomials {
    pub fn new(n: usize) -> Self {
        let mut pairs = Vec::new();
        let mut pair_index = vec![usize::MAX; n * n];
        for i in 0..n {
            for j in i..n {
                pair_index[i * n + j] = pairs.len();
                pair_index[j * n + i] = pairs.len();
                pairs.push([i, j]);
            }
        }
        let mut triples = Vec::new();
        let mut triple_index = vec![usize::MAX; n * n * n];
        for i in 0..n {
            for j in i..n {
                for k in j..n {
                    triple_index[(i * n + j) * n + k] = triples.len();
                    triples.push((pair_index[i * n + j], k));
                }
            }
        }
        let mut quads = Vec::new();
        let mut quad_pairs = Vec::new();
        for i in 0..n {
            for j in i..n {
                for k in j..n {
                    for l in k..n {
                        quads.push([i, j, k, l]);
                        quad_pairs.push((pair_index[i * n + j], pair_index[k * n + l]));
                    }
                }
            }
        }
        Self {
            n,
            pairs,
            pair_index,
            triples,
            triple_index,
            quads,
            quad_pairs,
        }
    }

    /// Position of the pair `(i, j)` (any order).
    pub fn pair(&self, i: usize, j: usize) -> usize {
        self.pair_index[i * self.n + j]
    }

    /// Position of the sorted triple `i ≤ j ≤ k`.
    pub fn triple(&self, i: usize, j: usize, k: usize) -> usize {
        self.triple_index[(i * self.n + j) * self.n + k]
    }
}

/// Number of distinct orderings of the sorted index tuple `q` (`4! / ∏ multiplicity!`).
pub fn multiplicity(q: &[usize; 4]) -> f64 {
    let mut result = 24.0;
    let mut run = 1.0;
    for t in 1..4 {
        if q[t] == q[t - 1] {
            run += 1.0;
            result /= run;
        } else {
            run = 1.0;
        }
    }
    result
}

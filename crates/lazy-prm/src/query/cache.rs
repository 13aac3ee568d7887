//! What a scene's queries keep: each edge's and node's verdict, and the
//! search's buffers.

use super::*;

pub(super) const UNKNOWN: u8 = 0;
pub(super) const VALID: u8 = 1;
pub(super) const INVALID: u8 = 2;

/// What is known about each roadmap edge in one scene. Reuse it for every
/// query in that scene; for a new scene, [`EdgeCache::clear`] it (or make
/// a new one, [`Roadmap::edge_cache`]).
#[derive(Debug, Clone)]
pub struct EdgeCache {
    /// By the edge's slot in the search rows.
    pub(super) status: Vec<u8>,
    pub(super) nodes: Vec<u8>,
    /// The edge slots and nodes given a verdict since the last clear, so
    /// that clearing costs what was checked, not the roadmap's size;
    /// `None` before the first clear (a cache used for one scene keeps no
    /// list) and once there were too many to be worth keeping.
    pub(super) touched: Option<(Vec<u32>, Vec<u32>)>,
    /// The search's per-vertex buffers, kept between queries.
    pub(super) vertices: Vertices,
    /// The reachability check's marks, kept between queries.
    pub(super) marks: Marks,
}

impl EdgeCache {
    /// Forgets every verdict, for a new scene, and keeps the buffers: a
    /// query after it checks everything afresh, as with a new cache,
    /// without the new cache's allocation and zeroing (about 20 MB at
    /// 295,000 nodes, several percent of a query there). Costs what the
    /// queries since the last clear checked (the first clear of a cache
    /// fills its statuses once).
    pub fn clear(&mut self) {
        match &mut self.touched {
            Some((edges, nodes)) => {
                for &e in edges.iter() {
                    self.status[e as usize] = UNKNOWN;
                }
                for &v in nodes.iter() {
                    self.nodes[v as usize] = UNKNOWN;
                }
                edges.clear();
                nodes.clear();
            }
            None => {
                self.status.fill(UNKNOWN);
                self.nodes.fill(UNKNOWN);
                self.touched = Some((Vec::new(), Vec::new()));
            }
        }
    }

    /// Records a verdict on the edge in search-row slot `e`.
    pub(super) fn set_edge(&mut self, e: usize, status: u8) {
        if self.status[e] == UNKNOWN {
            self.touch(e, true);
        }
        self.status[e] = status;
    }

    /// Records a verdict on node `v` (search position).
    pub(super) fn set_node(&mut self, v: usize, status: u8) {
        if self.nodes[v] == UNKNOWN {
            self.touch(v, false);
        }
        self.nodes[v] = status;
    }

    pub(super) fn touch(&mut self, i: usize, edge: bool) {
        let Some((edges, nodes)) = &mut self.touched else {
            return;
        };
        // Past a sixteenth of the edges, clearing by filling is cheap
        // beside the checks that were made.
        if edges.len() + nodes.len() > self.status.len() / 16 {
            self.touched = None;
            return;
        }
        // Slots and nodes are below `u32::MAX` (the rows' own indices).
        if edge {
            edges.push(i as u32);
        } else {
            nodes.push(i as u32);
        }
    }

    /// Edges known to be free.
    pub fn n_valid(&self) -> usize {
        self.status.iter().filter(|&&s| s == VALID).count()
    }

    /// Edges known to collide.
    pub fn n_invalid(&self) -> usize {
        self.status.iter().filter(|&&s| s == INVALID).count()
    }

    /// Nodes known to collide (their edges are unusable too).
    pub fn n_invalid_nodes(&self) -> usize {
        self.nodes.iter().filter(|&&s| s == INVALID).count()
    }

    /// Whether node `v`, at `state`, is free: asked of `checker` once a
    /// scene, and counted in `checks` when it is.
    pub(super) fn node_free<S, C: EdgeChecker<S>>(
        &mut self,
        v: usize,
        state: &S,
        checker: &C,
        checks: &mut usize,
    ) -> Result<bool, PrmError> {
        if self.nodes[v] == UNKNOWN {
            *checks += 1;
            let free = checker
                .state_free(state)
                .map_err(|e| PrmError::Checker(Box::new(e)))?;
            self.set_node(v, if free { VALID } else { INVALID });
        }
        Ok(self.nodes[v] == VALID)
    }
}

/// Which end's search reached each node, by generation stamp (two values
/// a query), so a query costs what it touches, not the roadmap's size.
#[derive(Debug, Clone, Default)]
pub(crate) struct Marks {
    pub(super) mark: Vec<u32>,
    pub(super) generation: u32,
}

impl Marks {
    /// Forgets every mark; sized for `n` nodes. Returns the start's and
    /// the goal's mark.
    pub(super) fn reset(&mut self, n: usize) -> (u32, u32) {
        if self.mark.len() != n {
            *self = Self {
                mark: vec![0; n],
                generation: 0,
            };
        }
        if self.generation >= u32::MAX - 2 {
            self.mark.fill(0);
            self.generation = 0;
        }
        self.generation += 2;
        (self.generation - 1, self.generation)
    }

    pub(super) fn get(&self, v: usize) -> u32 {
        self.mark[v]
    }

    pub(super) fn set(&mut self, v: usize, m: u32) {
        self.mark[v] = m;
    }
}

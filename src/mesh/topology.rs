//! Edge adjacency of a polygon mesh: which faces share each edge, and in which direction
//! they traverse it. Built by sorting, so it is deterministic and needs no hashing.

use super::PolyMesh;

/// Undirected edges of a mesh and the face corners that use them.
#[derive(Debug, Clone, Default)]
pub struct EdgeMap {
    /// Each edge's endpoints, smaller index first.
    pub edges: Vec<[u32; 2]>,
    /// `edge_starts[e]..edge_starts[e + 1]` indexes `edge_uses` for edge `e`.
    pub edge_starts: Vec<u32>,
    /// The uses of each edge: (face, corner) where the face's edge from `corner` to
    /// `corner + 1` is this edge.
    pub edge_uses: Vec<EdgeUse>,
    /// The edge id of each face corner, laid out like `PolyMesh::indices`: the edge from
    /// corner `k` to corner `k + 1` of the face.
    pub corner_edges: Vec<u32>,
}

/// One face's use of an edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EdgeUse {
    /// The face.
    pub face: u32,
    /// The corner the edge starts from, in the face's order.
    pub corner: u32,
    /// True when the face goes from the larger to the smaller endpoint index.
    pub reversed: bool,
}

impl EdgeMap {
    /// Build the edge map of `mesh`. Edges of a face that repeats a vertex consecutively
    /// (a zero-length edge) are recorded like any other, so counts stay consistent.
    ///
    /// The corners are bucketed by their edge's smaller endpoint (a counting sort), then
    /// each vertex's few corners sorted by (larger endpoint, corner): the order of one sort
    /// by (edge, corner), at 8 bytes a corner instead of 16 and in linear time, which is
    /// what lets `lagrt info` answer on millions of faces.
    pub fn new(mesh: &PolyMesh) -> EdgeMap {
        let corners = mesh.indices.len();
        let vertices = mesh.indices.iter().max().map_or(0, |&v| v as usize + 1);
        // Which face owns each index slot.
        let mut face_of_slot = vec![0u32; corners];
        for f in 0..mesh.face_count() {
            for s in mesh.face_starts[f]..mesh.face_starts[f + 1] {
                face_of_slot[s as usize] = f as u32;
            }
        }
        let edge_of_slot = |s: usize| {
            let f = face_of_slot[s] as usize;
            let (start, end) = (
                mesh.face_starts[f] as usize,
                mesh.face_starts[f + 1] as usize,
            );
            let (a, b) = (
                mesh.indices[s],
                mesh.indices[if s + 1 == end { start } else { s + 1 }],
            );
            (a.min(b), a.max(b))
        };
        // ends[v] is where vertex v's bucket ends, after the counting sort.
        let mut ends = vec![0u32; vertices + 1];
        for s in 0..corners {
            ends[edge_of_slot(s).0 as usize + 1] += 1;
        }
        for v in 1..=vertices {
            ends[v] += ends[v - 1];
        }
        let mut bucketed = vec![(0u32, 0u32); corners];
        for s in 0..corners {
            let (lo, hi) = edge_of_slot(s);
            let at = &mut ends[lo as usize];
            bucketed[*at as usize] = (hi, s as u32);
            *at += 1;
        }
        let bucket = |v: usize| {
            let begin = if v == 0 { 0 } else { ends[v - 1] as usize };
            begin..ends[v] as usize
        };
        let mut edge_count = 0;
        for v in 0..vertices {
            let b = &mut bucketed[bucket(v)];
            b.sort_unstable();
            edge_count += b.chunk_by(|x, y| x.0 == y.0).count();
        }
        let mut map = EdgeMap {
            edges: Vec::with_capacity(edge_count),
            edge_starts: Vec::with_capacity(edge_count + 1),
            edge_uses: Vec::with_capacity(corners),
            corner_edges: vec![0; corners],
        };
        for lo in 0..vertices {
            for run in bucketed[bucket(lo)].chunk_by(|x, y| x.0 == y.0) {
                let e = map.edges.len() as u32;
                map.edges.push([lo as u32, run[0].0]);
                map.edge_starts.push(map.edge_uses.len() as u32);
                for &(_, slot) in run {
                    let face = face_of_slot[slot as usize];
                    map.edge_uses.push(EdgeUse {
                        face,
                        corner: slot - mesh.face_starts[face as usize],
                        reversed: mesh.indices[slot as usize] != lo as u32,
                    });
                    map.corner_edges[slot as usize] = e;
                }
            }
        }
        map.edge_starts.push(map.edge_uses.len() as u32);
        map
    }

    /// Number of undirected edges.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// The face corners that use edge `e`.
    pub fn uses(&self, e: usize) -> &[EdgeUse] {
        &self.edge_uses[self.edge_starts[e] as usize..self.edge_starts[e + 1] as usize]
    }

    /// True when exactly one face uses edge `e` (a hole's rim or an open sheet's border).
    pub fn is_boundary(&self, e: usize) -> bool {
        self.uses(e).len() == 1
    }

    /// True when more than two faces use edge `e` (a fin).
    pub fn is_non_manifold(&self, e: usize) -> bool {
        self.uses(e).len() > 2
    }

    /// The faces across each edge of face `f` (none for boundary edges; all others for
    /// non-manifold edges), for neighbour-based methods.
    pub fn face_neighbours<'a>(
        &'a self,
        mesh: &'a PolyMesh,
        f: usize,
    ) -> impl Iterator<Item = u32> + 'a {
        let slots = mesh.face_starts[f] as usize..mesh.face_starts[f + 1] as usize;
        slots.flat_map(move |s| {
            let e = self.corner_edges[s] as usize;
            self.uses(e)
                .iter()
                .filter(move |u| u.face as usize != f)
                .map(|u| u.face)
        })
    }
}

impl EdgeMap {
    /// The number of fans around each vertex: its corners joined across edges that exactly
    /// two faces share. A manifold vertex has one fan; a bow-tie tip or a fin's end has
    /// more; an isolated vertex has none. Subdivision keeps vertices of several fans fixed,
    /// since no single ring of neighbours describes the surface there.
    pub fn vertex_fans(&self, mesh: &PolyMesh) -> Vec<u32> {
        let fan = self.corner_fans(mesh, |_| true);
        // Each fan has one root corner, a corner of its vertex.
        let mut fans = vec![0u32; mesh.positions.len()];
        for (s, &root) in fan.iter().enumerate() {
            if root as usize == s {
                fans[mesh.indices[s] as usize] += 1;
            }
        }
        fans
    }

    /// The fan of every face corner (laid out like `PolyMesh::indices`), named by one of
    /// its corners: corners of a vertex are joined across the edges `joins` accepts among
    /// those that exactly two faces share. Smooth-by-angle splits vertices by these fans,
    /// with the creases left out of `joins`.
    pub fn corner_fans(&self, mesh: &PolyMesh, joins: impl Fn(usize) -> bool) -> Vec<u32> {
        let mut parent: Vec<u32> = (0..mesh.indices.len() as u32).collect();
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                p[x as usize] = p[p[x as usize] as usize];
                x = p[x as usize];
            }
            x
        }
        let slot = |u: &EdgeUse, offset: u32| {
            let start = mesh.face_starts[u.face as usize];
            let n = mesh.face_starts[u.face as usize + 1] - start;
            start + (u.corner + offset) % n
        };
        for e in 0..self.edge_count() {
            let &[a, b] = self.uses(e) else { continue };
            if !joins(e) {
                continue;
            }
            for off_a in 0..2 {
                let sa = slot(&a, off_a);
                let va = mesh.indices[sa as usize];
                for off_b in 0..2 {
                    let sb = slot(&b, off_b);
                    if mesh.indices[sb as usize] == va {
                        let (ra, rb) = (find(&mut parent, sa), find(&mut parent, sb));
                        parent[ra as usize] = rb;
                    }
                }
            }
        }
        // Unions only join corners of one vertex, so each root is a corner of its vertex.
        (0..mesh.indices.len() as u32)
            .map(|s| find(&mut parent, s))
            .collect()
    }
}

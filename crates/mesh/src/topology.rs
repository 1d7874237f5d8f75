//! [`Topology`]: which triangles meet at each vertex, across each edge and around each
//! triangle. Index data only: it stays valid when the mesh is moved.

/// No neighbour across this edge (an open border).
pub const NO_NEIGHBOUR: u32 = u32::MAX;

/// The adjacency of a triangle mesh, in compressed rows (one allocation per table).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topology {
    /// Triangles around vertex v: `vertex_faces[vertex_offsets[v]..vertex_offsets[v + 1]]`.
    vertex_offsets: Vec<u32>,
    vertex_faces: Vec<u32>,
    /// Neighbour across edge k (a-b, b-c, c-a) of each triangle, [`NO_NEIGHBOUR`] on a border.
    edge_neighbours: Vec<[u32; 3]>,
    /// The 1-ring of triangle t (every other triangle sharing a vertex with it), sorted:
    /// `ring[ring_offsets[t]..ring_offsets[t + 1]]`.
    ring_offsets: Vec<u32>,
    ring: Vec<u32>,
}

impl Topology {
    /// Builds the tables for `triangles` over `vertex_count` vertices (indices must be in
    /// range, which [`crate::Mesh::new`] has checked).
    pub(crate) fn new(triangles: &[[u32; 3]], vertex_count: usize) -> Self {
        let mut vertex_offsets = vec![0u32; vertex_count + 1];
        for tri in triangles {
            for &v in tri {
                vertex_offsets[v as usize + 1] += 1;
            }
        }
        for v in 0..vertex_count {
            vertex_offsets[v + 1] += vertex_offsets[v];
        }
        let mut fill = vertex_offsets.clone();
        let mut vertex_faces = vec![0u32; 3 * triangles.len()];
        for (t, tri) in triangles.iter().enumerate() {
            for &v in tri {
                vertex_faces[fill[v as usize] as usize] = t as u32;
                fill[v as usize] += 1;
            }
        }
        let mut topology = Self {
            vertex_offsets,
            vertex_faces,
            edge_neighbours: Vec::with_capacity(triangles.len()),
            ring_offsets: Vec::with_capacity(triangles.len() + 1),
            ring: Vec::new(),
        };
        topology.ring_offsets.push(0);
        let mut around: Vec<u32> = Vec::new();
        for (t, tri) in triangles.iter().enumerate() {
            around.clear();
            for &v in tri {
                around.extend(topology.faces_at(v).iter().filter(|&&o| o as usize != t));
            }
            around.sort_unstable();
            around.dedup();
            topology.ring.extend_from_slice(&around);
            topology.ring_offsets.push(topology.ring.len() as u32);
        }
        for (t, tri) in triangles.iter().enumerate() {
            let across = |k: usize| {
                let (u, v) = (tri[k], tri[(k + 1) % 3]);
                topology
                    .faces_at(u)
                    .iter()
                    .copied()
                    .find(|&o| o as usize != t && triangles[o as usize].contains(&v))
                    .unwrap_or(NO_NEIGHBOUR)
            };
            let neighbours = [across(0), across(1), across(2)];
            topology.edge_neighbours.push(neighbours);
        }
        topology
    }

    /// Triangles that share vertex `v`.
    #[inline]
    pub fn faces_at(&self, v: u32) -> &[u32] {
        let v = v as usize;
        &self.vertex_faces[self.vertex_offsets[v] as usize..self.vertex_offsets[v + 1] as usize]
    }

    /// Neighbours across the three edges (a-b, b-c, c-a) of triangle `t`, [`NO_NEIGHBOUR`]
    /// on a border.
    #[inline]
    pub fn edge_neighbours(&self, t: usize) -> [u32; 3] {
        self.edge_neighbours[t]
    }

    /// The 1-ring of triangle `t`: every other triangle that shares a vertex with it, sorted.
    #[inline]
    pub fn ring(&self, t: usize) -> &[u32] {
        &self.ring[self.ring_offsets[t] as usize..self.ring_offsets[t + 1] as usize]
    }
}

//! The paper's renderer: every ray against every triangle, no acceleration structure.
//! Kept as a baseline so the tables can show what the paper's time ratios become with and
//! without a BVH.

use glam::Vec3;

use super::triangle::{self, RayPre, TriSoa};
use super::{Counters, Hit, Intersect, Ray};

/// All triangles in a flat list.
#[derive(Debug, Clone, Default)]
pub struct BruteForce {
    /// The non-degenerate triangles, transposed, with their index in the caller's list.
    tris: Vec<(u32, TriSoa)>,
}

impl BruteForce {
    /// Keep a copy of `tris`; hit indices refer to positions in it.
    pub fn new(tris: &[[Vec3; 3]]) -> Self {
        BruteForce {
            tris: tris
                .iter()
                .enumerate()
                .filter(|(_, t)| !triangle::is_degenerate(t))
                .map(|(i, t)| (i as u32, TriSoa::new(t)))
                .collect(),
        }
    }
}

impl Intersect for BruteForce {
    fn intersect(&self, ray: &Ray, mut t_max: f32, counters: &mut Counters) -> Option<Hit> {
        let pre = RayPre::new(ray);
        let mut hit: Option<Hit> = None;
        counters.triangle_tests += self.tris.len() as u64;
        for (i, tri) in &self.tris {
            if let Some((t, b)) = triangle::intersect_soa(&pre, tri, t_max) {
                // The test keeps hits at `t_max` itself; a tie goes to the lower index,
                // met first here, as the BVH's rule has it.
                if super::bvh::replaces(t, *i, t_max, hit.map_or(u32::MAX, |h| h.tri)) {
                    t_max = t;
                    hit = Some(Hit { t, tri: *i, b });
                }
            }
        }
        hit
    }

    fn occluded(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> bool {
        let pre = RayPre::new(ray);
        for (_, tri) in &self.tris {
            counters.triangle_tests += 1;
            if triangle::intersect_soa(&pre, tri, t_max).is_some() {
                return true;
            }
        }
        false
    }
}

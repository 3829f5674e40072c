//! Ray-triangle intersection and the acceleration structures that answer "what does this
//! ray hit first" (closest hit) and "does it hit anything" (any hit, for shadows).
//!
//! Knows triangles and rays, nothing of shading.

pub mod bench;
pub mod brute;
pub mod bvh;
mod bvh_build;
pub(crate) mod bvh_pages;
mod lanes;
pub mod offset;
pub mod packet;
pub mod patch;
pub mod patch_bvh;
pub mod patch_conic;
mod patch_prism;
pub mod triangle;

use glam::Vec3;

pub use brute::BruteForce;
pub use bvh::Bvh;

/// A ray `o + t d`. `d` need not be unit length.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Ray {
    pub o: Vec3,
    pub d: Vec3,
}

/// The closest hit of a ray with a triangle set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit.
    pub t: f32,
    /// Index of the triangle hit, in the caller's numbering.
    pub tri: u32,
    /// Barycentric coordinates of the hit: `p = b.x p0 + b.y p1 + b.z p2`.
    pub b: Vec3,
}

/// Counts of the work a query did, summed into [`crate::render::RenderStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub triangle_tests: u64,
    pub box_tests: u64,
}

/// What the renderer needs of a triangle set: closest hit and any hit.
pub trait Intersect: Sync {
    /// The closest hit with `0 < t <= t_max`: the least `t`, on a tie the lowest triangle
    /// index, whatever order the triangles are met in, as far as each hit's `t` is not
    /// below its boxes' rounded entry distances by more than the slab test's widening
    /// ([`bvh::WIDEN`], about 6 ulps). Slivers lying in one axis plane break that: the
    /// triangle test can round their `t` further below their flat boxes' common entry, so
    /// the first one found culls the other boxes, though one of them may hold a hit
    /// nearer still.
    fn intersect(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> Option<Hit>;
    /// True when anything is hit with `0 < t <= t_max`.
    fn occluded(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> bool;
    /// [`Intersect::intersect`] of each of `rays` (at most [`packet::PACKET_RAYS`], a tile of
    /// primary rays) into `hits`, with the same answers; one by one unless the structure
    /// traces packets.
    fn intersect_packet(
        &self,
        rays: &[Ray],
        t_max: f32,
        hits: &mut [Option<Hit>],
        counters: &mut Counters,
    ) {
        for (ray, hit) in rays.iter().zip(hits) {
            *hit = self.intersect(ray, t_max, counters);
        }
    }
    /// [`Intersect::occluded`] of each of `rays` (at most [`packet::PACKET_RAYS`], the
    /// shadow rays of a tile toward one light) with its own `t_max[i]`, into `occluded`,
    /// with the same answers; one by one unless the structure traces packets.
    fn occluded_packet(
        &self,
        rays: &[Ray],
        t_max: &[f32],
        occluded: &mut [bool],
        counters: &mut Counters,
    ) {
        for ((ray, &t), o) in rays.iter().zip(t_max).zip(occluded) {
            *o = self.occluded(ray, t, counters);
        }
    }
}

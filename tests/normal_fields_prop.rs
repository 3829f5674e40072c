//! Property: on random triangles, including near-degenerate ones, every normal field gives
//! a finite unit normal and a finite shadow-ray origin at random barycentrics.

mod common;

use glam::Vec3;
use lagrt::mesh::PolyMesh;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn point() -> impl Strategy<Value = Vec3> {
    prop::array::uniform3(-1.0f32..1.0).prop_map(Vec3::from_array)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, rng_seed: RngSeed::Fixed(0x1a9e_0004), ..ProptestConfig::default() })]

    #[test]
    fn normals_are_unit_and_finite(
        a in point(),
        b in point(),
        c in point(),
        d in point(),
        along in 0.0f32..1.0,
        squash in 0i32..9,
        bary in prop::collection::vec((0.0f32..=1.0, 0.0f32..=1.0), 8),
    ) {
        // Pull c towards the segment a-b by 10^-squash: up to aspect ratios of 1e8. A
        // second triangle across edge a-b gives the fields a neighbour.
        let foot = a + (b - a) * along;
        let c = foot + (c - foot) * 10f32.powi(-squash);
        let mesh = PolyMesh::from_faces("random", vec![a, b, c, d], &[vec![0, 1, 2], vec![1, 0, 3]]);
        for method in common::METHODS {
            let prepared = common::prepare_method(&mesh, method);
            let tri = &prepared.mesh;
            let points: Vec<_> = (0..tri.tris.len() as u32)
                .flat_map(|t| {
                    bary.iter().map(move |&(u, v)| {
                        let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
                        common::surface_point(tri, t, Vec3::new(u, v, 1.0 - u - v))
                    })
                })
                .collect();
            // Triangle 1-0-3 has random corners: there are points to check.
            prop_assert!(!points.is_empty(), "{method}: no triangle");
            for (n, s) in common::evaluate(&prepared.field, tri, &points) {
                prop_assert!(n.is_finite() && (n.length() - 1.0).abs() < 1e-4, "{method}: {n}");
                prop_assert!(s.is_finite(), "{method}: shadow point {s}");
            }
        }
    }
}

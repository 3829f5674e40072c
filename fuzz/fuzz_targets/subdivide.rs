//! Subdivision of arbitrary small polygon meshes: any vertex positions (finite), any faces
//! of at least three in-range corners (repeated corners, fins, bow-ties, opposite windings
//! included), every scheme at one or two levels. Never panics, and the result passes the
//! mesh invariants with finite positions.
#![no_main]

use glam::Vec3;
use lagrt::mesh::PolyMesh;
use lagrt::method::Scheme;
use lagrt::smoothing::subdivision::subdivide;
use libfuzzer_sys::fuzz_target;

/// Up to 16 vertices on a small integer grid (coincident vertices are likely), then faces
/// of 3 to 6 corners from the remaining bytes.
fn mesh(data: &[u8]) -> Option<PolyMesh> {
    let (&n, rest) = data.split_first()?;
    let n = (n % 16 + 3) as usize;
    if rest.len() < 3 * n {
        return None;
    }
    let (coords, mut rest) = rest.split_at(3 * n);
    let positions = coords
        .chunks_exact(3)
        .map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) / 16.0 - 8.0)
        .collect();
    let mut faces = Vec::new();
    while let Some((&len, tail)) = rest.split_first() {
        let len = (len % 4 + 3) as usize;
        if tail.len() < len || faces.len() == 24 {
            break;
        }
        faces.push(tail[..len].iter().map(|&i| (i as usize % n) as u32).collect());
        rest = &tail[len..];
    }
    (!faces.is_empty()).then(|| PolyMesh::from_faces("fuzz", positions, &faces))
}

fuzz_target!(|data: &[u8]| {
    let Some(m) = mesh(data) else {
        return;
    };
    for scheme in [Scheme::Simple, Scheme::CatmullClark, Scheme::Loop] {
        for levels in 1..=2 {
            let out = subdivide(&m, scheme, levels).expect("small meshes are under the cap");
            out.check().expect("subdivision keeps the mesh invariants");
        }
    }
});

//! Catmull-Clark level 2 of the bunny (3674 triangles -> 44088 quads): the budget
//! is 50 ms single-threaded in release.

use criterion::{criterion_group, criterion_main, Criterion};

use lagrt::method::Scheme;
use lagrt::smoothing::subdivision::subdivide;

fn catmull_clark_bunny(c: &mut Criterion) {
    let bunny = lagrt::mesh::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/meshes/bunny.obj"
    ))
    .expect("the bunny ships with the repository");
    c.bench_function("catmull-clark:2 bunny", |b| {
        b.iter(|| subdivide(&bunny, Scheme::CatmullClark, 2).expect("within limits"))
    });
}

criterion_group!(benches, catmull_clark_bunny);
criterion_main!(benches);

//! A full 512x512 frame with shadows and reflections: the bunny on a ground plane, with a
//! mirror-like material, one shadow-casting light, phong shading.
//!
//! `cargo bench --bench frame`

use criterion::{criterion_group, criterion_main, Criterion};
use lagrt::flow::{self, RunConfig};
use lagrt::method::Method;
use lagrt::render::SceneFile;

const SCENE: &str = "\
width = 512
height = 512
[material]
reflectivity = 0.35
[ground]
reflectivity = 0.25
";

fn frame(c: &mut Criterion) {
    let mesh = lagrt::mesh::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/meshes/bunny.obj"
    ))
    .expect("bunny loads");
    let mut group = c.benchmark_group("frame");
    group.sample_size(10);
    for threads in [1, 2] {
        let cfg = RunConfig {
            method: Some("phong".parse::<Method>().expect("method")),
            scene: SceneFile::parse(SCENE).expect("scene"),
            threads,
            ..Default::default()
        };
        // The scene must exercise what the benchmark claims.
        let check = flow::run(&mesh, &cfg, None, None).expect("renders");
        assert!(check.record.rays_shadow > 0 && check.record.rays_reflection > 0);
        group.bench_function(
            format!("bunny_512x512_shadows_reflections_{threads}t"),
            |b| b.iter(|| flow::run(&mesh, &cfg, None, None).expect("renders")),
        );
    }
    group.finish();
}

criterion_group!(benches, frame);
criterion_main!(benches);

//! OBJ + MTL: the bytes up to the first `\x01` are the OBJ file, the rest the MTL file
//! every `mtllib` names. Loading never panics, and a mesh that loads passes the mesh
//! invariants and prepares for every method without panicking.
#![no_main]

use lagrt::mesh::obj::{read, read_mtl};
use lagrt::method::Method;
use lagrt::smoothing::prepare;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|&b| b == 1).unwrap_or(data.len());
    let (obj, mtl) = (&data[..split], data.get(split + 1..).unwrap_or_default());
    let mut materials = |_: &str| read_mtl(mtl);
    let Ok(mesh) = read(obj, "fuzz", "fuzz.obj", &mut materials, &mut |_| {}) else {
        return;
    };
    mesh.check().expect("a loaded mesh passes its invariants");
    if mesh.indices.len() <= 64 {
        for m in Method::ALL {
            let _ = prepare(&mesh, m);
        }
    }
});

//! The ray file of `lagrt bench --rays-file`: any bytes give rays that are all finite with
//! non-zero directions, one per 24 bytes, or an error; never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(rays) = lagrt::accel::bench::parse_rays(data) {
        assert_eq!(rays.len() * lagrt::accel::bench::RAY_BYTES, data.len());
        for r in &rays {
            assert!(r.o.is_finite() && r.d.is_finite() && r.d != glam::Vec3::ZERO);
        }
    }
});

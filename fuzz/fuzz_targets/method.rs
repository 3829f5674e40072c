//! Method strings: parsing never panics, and every string that parses prints back to a
//! string that parses to the same method.
#![no_main]

use lagrt::method::Method;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|s: &str| {
    if let Ok(m) = s.parse::<Method>() {
        let printed = m.to_string();
        assert_eq!(printed.parse::<Method>().ok(), Some(m), "{s:?} printed as {printed:?}");
    }
});

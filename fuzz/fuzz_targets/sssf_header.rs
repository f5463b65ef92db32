//! The header-only reader (`inspect`) on arbitrary bytes: an error or a
//! header, never a panic, never a section decompressed; and it agrees with
//! the full reader: a file that opens has the header the header-only
//! reader gives.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::model::{AnyModel, Representation, header_from_bytes};

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz.sssf");
    let header = header_from_bytes(path, data);
    if let Ok(model) = AnyModel::from_bytes(path, data) {
        let (h, sizes) = header.expect("a file that opens has a readable header");
        // as JSON: a NaN statistic (null) equals itself there
        let json = |h: &sssfactor::model::Header| serde_json::to_value(h).expect("serializes");
        assert_eq!(json(&h), json(model.header()));
        let sizes_json = serde_json::to_value(&sizes).expect("serializes");
        assert_eq!(sizes_json, serde_json::to_value(model.section_sizes()).expect("serializes"));
    }
    // a checkpoint is told apart by its header alone
    let _ = sssfactor::checkpoint::looks_like_checkpoint(data);
});

//! The MCAP reader on arbitrary bytes, with the strict and the tolerant options: no panic, no
//! abort (run with `-rss_limit_mb` well above 3 x the chunk limit set here).
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssmnet_msgs::bag::{BagReader, ReadOptions};

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("sssmnet-fuzz-{}.mcap", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    for options in [ReadOptions::default(), ReadOptions::tolerant()] {
        let options = ReadOptions { max_chunk_size: 64 << 20, ..options };
        if let Ok(bag) = BagReader::open_with(&path, &options) {
            for item in bag.messages() {
                let _ = item;
            }
        }
    }
});

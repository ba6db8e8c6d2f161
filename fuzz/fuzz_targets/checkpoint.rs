//! The checkpoint decoder: any bytes give a checkpoint or an error, never a panic. Inputs that
//! start with the magic are re-signed (length and SHA-256) so the payload decoder is reached.
#![no_main]

use kinevo_master::checkpoint::Checkpoint;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzzed.kvck");
    let _ = Checkpoint::decode(data, path);
    if data.len() >= 20 {
        use sha2::Digest;
        let mut bytes = b"KINEVOCK".to_vec();
        bytes.extend_from_slice(&2u32.to_le_bytes());
        bytes.extend_from_slice(&((data.len() - 12) as u64).to_le_bytes());
        bytes.extend_from_slice(&data[12..]);
        let digest = sha2::Sha256::digest(&bytes);
        bytes.extend_from_slice(&digest);
        let _ = Checkpoint::decode(&bytes, path);
    }
});

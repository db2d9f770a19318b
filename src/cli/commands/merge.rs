//! `dahm merge PARTS… --json OUT`: the parts of a sharded study (see `crate::shard`)
//! back into the result the unsharded run writes. The files are read here, each bounded
//! in size before it is read; `crate::merge` verifies and joins them.

use crate::cli::outln;

use super::write_json;
use crate::cli::Failure;
use crate::cli::args::MergeArgs;
use crate::shard::MergeError;

/// The largest part file `dahm merge` reads.
pub const MAX_PART_BYTES: u64 = 256 << 20;

pub fn run(args: &MergeArgs) -> Result<(), Failure> {
    let bad = |file: &std::path::Path, message: String| {
        Failure::bad(MergeError::File {
            file: file.display().to_string(),
            message,
        })
    };
    let mut texts: Vec<(String, String)> = Vec::new();
    for path in &args.parts {
        // Bounded before it is read.
        let size = std::fs::metadata(path)
            .map_err(|e| bad(path, format!("cannot read: {e}")))?
            .len();
        if size > MAX_PART_BYTES {
            return Err(bad(
                path,
                format!("{size} bytes; a part is at most {MAX_PART_BYTES} (256 MiB)"),
            ));
        }
        let text =
            std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
        texts.push((path.display().to_string(), text));
    }
    let merged = crate::merge::merge_texts(&texts).map_err(Failure::bad)?;
    write_json(&args.json, &merged.result)?;
    outln!(
        "merged {} parts of {} ({} shards): {}",
        texts.len(),
        merged.kind,
        merged.shards,
        args.json.display()
    );
    Ok(())
}

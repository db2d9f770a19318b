#![no_main]
// `dahm merge` on up to four parts: the input split at ASCII record separators (0x1E),
// each piece a part's text, verified and joined by dahm::merge::merge_texts as the
// command does (the file reading is the command's only other work).
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let parts = dahm::merge::split_parts(data);
    let _ = dahm::merge::merge_texts(&parts);
});

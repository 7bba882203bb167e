//! The committed fuzz corpora (rust_core/fuzz/corpus/TARGET, crashes found and fixed included)
//! replayed through their targets on stable: a panic on any input fails, naming the file.
#![cfg(feature = "fuzzing")]

use rust_core::fuzzing::TARGETS;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

#[test]
fn every_committed_fuzz_input_runs_through_its_target_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz")
        .join("corpus");
    let mut failed = Vec::new();
    for (name, target) in TARGETS {
        let mut files: Vec<_> = std::fs::read_dir(root.join(name))
            .unwrap_or_else(|e| panic!("no corpus for target {name}: {e}"))
            .map(|e| e.expect("a readable corpus entry").path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "the corpus of {name} is empty");
        for file in files {
            let data = std::fs::read(&file).expect("a readable corpus file");
            if catch_unwind(AssertUnwindSafe(|| target(&data))).is_err() {
                failed.push(file.display().to_string());
            }
        }
    }
    assert!(failed.is_empty(), "inputs that panic: {failed:?}");
}

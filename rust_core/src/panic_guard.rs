//! Panics stopped at the boundary: a call that panics returns an error naming it instead, so no
//! panic reaches Python (where it would be a BaseException that `except Exception` misses).

use std::any::Any;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// `body`'s result, or the message "rust_core.NAME: internal error (please report it): PANIC".
pub fn catch<T>(name: &str, body: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(body)).map_err(|payload| {
        format!(
            "rust_core.{name}: internal error (please report it): {}",
            message(&*payload)
        )
    })
}

fn message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".to_string())
}

#[cfg(test)]
mod tests {
    use super::catch;

    #[test]
    fn a_panicking_call_becomes_an_error_naming_the_call_and_the_panic() {
        let got = catch("refine_depth", || -> i32 {
            panic!("index {} out of range", 7)
        });
        assert_eq!(
            got,
            Err(
                "rust_core.refine_depth: internal error (please report it): index 7 out of range"
                    .into()
            )
        );
        let got = catch("kabsch", || -> i32 { std::panic::panic_any(3u8) });
        assert!(got.unwrap_err().ends_with("a panic without a message"));
        assert_eq!(catch("kabsch", || 5), Ok(5));
    }
}

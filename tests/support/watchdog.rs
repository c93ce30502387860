//! The fuzz targets' watchdog: a case that runs longer than its limit is a hang, and the whole
//! run stops, printing the input that hung.

use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The case being run and when it started.
static CURRENT: Mutex<Option<(Instant, String)>> = Mutex::new(None);

/// Starts the watchdog thread once; it exits the process (code 3) when a case exceeds `limit`.
pub fn start(limit: Duration) {
    static STARTED: OnceLock<()> = OnceLock::new();
    STARTED.get_or_init(|| {
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(500));
            let current = CURRENT.lock().unwrap_or_else(|e| e.into_inner());
            if let Some((start, input)) = current.as_ref() {
                if start.elapsed() > limit {
                    eprintln!("HANG: a case ran for more than {limit:?}:\n{input}");
                    std::process::exit(3);
                }
            }
        });
    });
}

/// Marks `input` as the case now running.
pub fn begin(input: String) {
    *CURRENT.lock().unwrap_or_else(|e| e.into_inner()) = Some((Instant::now(), input));
}

/// Marks the case as finished.
pub fn end() {
    *CURRENT.lock().unwrap_or_else(|e| e.into_inner()) = None;
}

//! The ffmpeg check of the video tests. CI installs ffmpeg (.ci/run), so a missing ffmpeg
//! fails the test; it is skipped only when `PACT_SKIP_FFMPEG_TESTS=1` says so explicitly.
//! Included with `#[path = "common/ffmpeg.rs"] mod ffmpeg;`.

/// Whether the video part of a test should run: true if an ffmpeg that can encode video is
/// installed; false (with a "skipped" line) if it is not and `PACT_SKIP_FFMPEG_TESTS=1`;
/// otherwise the test fails saying how to install ffmpeg or skip.
pub fn required(test: &str) -> bool {
    if pact::dataset::video::ffmpeg_available() {
        return true;
    }
    if std::env::var("PACT_SKIP_FFMPEG_TESTS").as_deref() == Ok("1") {
        eprintln!("{test}: skipped (no ffmpeg that can encode video; PACT_SKIP_FFMPEG_TESTS=1)");
        return false;
    }
    panic!(
        "{test} needs an ffmpeg that can encode video (libsvtav1 or libx264): install ffmpeg \
         (Debian: apt-get install ffmpeg) or set PACT_SKIP_FFMPEG_TESTS=1 to skip"
    );
}

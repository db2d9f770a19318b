//! The `dahm` command line; all logic lives in the library.

fn main() -> std::process::ExitCode {
    dahm::cli::run(std::env::args_os())
}

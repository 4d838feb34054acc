//! `publisher`: see `publisher --help` (the command line is in `publisher::cli`).

fn main() -> std::process::ExitCode {
    common::panic::abort_on_panic();
    publisher::cli::main(std::env::args_os())
}

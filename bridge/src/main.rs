//! `bridge`: see `bridge --help` (the command line is in `bridge::cli`).

fn main() -> std::process::ExitCode {
    common::panic::abort_on_panic();
    bridge::cli::main(std::env::args_os())
}

//! `classifier`: see `classifier --help` (the command line is in `classifier::cli`).

fn main() -> std::process::ExitCode {
    common::panic::abort_on_panic();
    classifier::cli::main(std::env::args_os())
}

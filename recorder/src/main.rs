//! `recorder`: see `recorder --help` (the command line is in `recorder::cli`).

fn main() -> std::process::ExitCode {
    common::panic::abort_on_panic();
    recorder::cli::main(std::env::args_os())
}

//! `recorder`: see `recorder --help` (the command line is in `recorder::cli`).

fn main() -> std::process::ExitCode {
    recorder::cli::main(std::env::args_os())
}

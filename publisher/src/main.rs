//! `publisher`: see `publisher --help` (the command line is in `publisher::cli`).

fn main() -> std::process::ExitCode {
    publisher::cli::main(std::env::args_os())
}

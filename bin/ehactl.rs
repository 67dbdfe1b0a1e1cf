//! `ehactl`: the command-line entry point; the commands are the library's ([`ehactl::cli`]).

fn main() -> std::process::ExitCode {
    ehactl::cli::main()
}

//! The `automoma` binary: the command line lives in the library (`automoma::cli`).

fn main() -> std::process::ExitCode {
    automoma::cli::main()
}

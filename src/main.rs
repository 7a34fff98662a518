//! The `rheotouch` binary: the command line lives in [`cli`], one file per command.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}

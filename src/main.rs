use clap::Parser;
use std::io::Write;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = kinsynth::cli::Cli::parse();
    match kinsynth::run::run(cli) {
        Ok(out) => {
            let _ = std::io::stdout().write_all(out.as_bytes());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("kinsynth: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

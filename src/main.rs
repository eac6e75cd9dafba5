use clap::Parser;

/// tdsteer: the Task-Difficulty Homeostasis steering model.
#[derive(Parser)]
#[command(name = "tdsteer", version)]
struct Cli {
    #[command(subcommand)]
    command: tdsteer::cli::CliCommand,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = tdsteer::cli::run(cli.command) {
        eprintln!("error: {e:#}");
        std::process::exit(tdsteer::cli::exit_code(&e));
    }
}

//! The `podokin` binary: see [`podokin::cli`].
use clap::Parser;

fn main() -> std::process::ExitCode {
    podokin::telemetry::init_logging();
    let cli = podokin::cli::Cli::parse();
    if let Some(arenas) = cli.malloc_arenas() {
        if !podokin::memory::cap_malloc_arenas(arenas) {
            eprintln!("podokin: the C library refused --malloc-arenas {arenas}; running with its default");
        }
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread().enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("podokin: cannot start the runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(podokin::cli::run(cli)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("podokin: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

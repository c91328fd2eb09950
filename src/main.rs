//! The `gpu-dem` command: parse the command line, call the library, map errors to exit codes.

fn main() {
    let code = match gpu_dem::cli::run(std::env::args_os()) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            2
        }
    };
    std::process::exit(code);
}

//! The `spritewalk` binary: see `spritewalk --help` and the README.

fn main() {
    std::process::exit(spritewalk::cli::main());
}

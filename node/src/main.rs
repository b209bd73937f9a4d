//! `sssmnet`: the command-line program of the SsSMnet stereo node.

mod cli;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    let argv: Vec<String> = std::env::args().collect();
    // `node` takes ROS 2 arguments (`--ros-args -r ... -p ...`), which are not clap's.
    if argv.get(1).map(String::as_str) == Some("node") {
        return cli::node::run(argv[2..].to_vec());
    }
    cli::run(cli::Cli::parse())
}

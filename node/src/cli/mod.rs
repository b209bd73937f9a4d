//! Subcommands. Each one is a thin edge over the learning core: it parses, loads, reports.

mod allocator;
mod bench;
mod common;
mod eval;
mod label;
pub mod node;
mod replay;
mod summary;
mod train;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "sssmnet", version, about = "Self-supervised stereo depth (SsSMnet) that keeps learning")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print the network as built, as one JSON object.
    Summary(summary::Args),
    /// Train self-supervised from stereo pairs (no ground truth).
    Train(Box<train::Args>),
    /// Score weights on pairs with ground truth, optionally after N self-supervised steps on each.
    Eval(eval::Args),
    /// Score the semi-global matcher's proxy labels on pairs with ground truth.
    Label(label::Args),
    /// Time inference and one training step.
    Bench(bench::Args),
    /// The live ROS 2 node (`sssmnet node --ros-args -p name:=value ...`); handled before parsing.
    #[command(disable_help_flag = true)]
    Node {
        #[arg(allow_hyphen_values = true, trailing_var_arg = true)]
        args: Vec<String>,
    },
    /// Run the node's pipeline over a rosbag2 bag: outputs, accuracy, online learning.
    Replay(replay::Args),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Summary(a) => summary::run(a),
        Command::Train(a) => train::run(*a),
        Command::Eval(a) => eval::run(a),
        Command::Label(a) => label::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Node { args } => node::run(args),
    }
}

/// The `sssmnet` program: `node` takes ROS 2 arguments (`--ros-args -r ... -p ...`), which are
/// not clap's; everything else is a clap subcommand.
pub fn main() -> anyhow::Result<()> {
    use clap::Parser;
    allocator::keep_tensor_buffers();
    let argv: Vec<String> = std::env::args().collect();
    if argv.get(1).map(String::as_str) == Some("node") {
        return node::run(argv[2..].to_vec());
    }
    run(Cli::parse())
}

//! `sssmnet`: the command-line program of the SsSMnet stereo node (see `sssmnet_node::cli`).

fn main() -> anyhow::Result<()> {
    sssmnet_node::cli::main()
}

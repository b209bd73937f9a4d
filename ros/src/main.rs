//! `sssmnet` as installed by colcon into `lib/sssmnet/` (`ros2 run sssmnet sssmnet node`).

fn main() -> anyhow::Result<()> {
    sssmnet_node::cli::main()
}

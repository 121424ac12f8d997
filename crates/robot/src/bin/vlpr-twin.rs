//! The digital twin: `vlpr-twin [--config twin.toml] [--anatomy A] [--target all] [--trials N]`.
fn main() -> anyhow::Result<()> {
    vlpr_robot::twin::cli_main(std::env::args().skip(1).collect())
}

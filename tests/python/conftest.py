import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
REPO = Path(__file__).resolve().parents[2]


def example_bin(name: str) -> str:
    """The Rust example binary `name` as `make test` builds it (`cargo build --workspace --release
    --all-targets`). Tests run the built binary: `cargo run -p <crate>` would resolve features for
    that crate alone and recompile about 20 crates (minutes)."""
    import pytest

    path = REPO / "target" / "release" / "examples" / name
    if not path.is_file():
        pytest.fail(f"{path} is missing: run `cargo build --workspace --release --all-targets` first")
    return str(path)

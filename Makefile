# Two commands do everything on a fresh Debian 12 machine:
#   make demo   -- install what is missing, build, run the main job
#   make test   -- install what is missing, check format and lints, run every test
.PHONY: demo test setup build

setup:
	@./scripts/setup.sh

build: setup
	@cargo build --release --quiet

demo: build
	@./target/release/avs render --scenario default --out out/demo
	@echo "demo: frames, truth.csv and camera.json are in out/demo/"

test: setup
	@cargo fmt --all -- --check
	@cargo clippy --release --quiet --all-targets -- -D warnings
	@cargo test --release

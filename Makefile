# The two commands a user needs; both set up everything on a fresh Debian 12 machine.
#   make demo   end-to-end demo on the built-in simulator
#   make test   build everything and run every test (C++ under ctest, Python under pytest)
.PHONY: demo test
demo:
	@scripts/setup.sh
	@scripts/build.sh release
	@.venv/bin/patterntrack demo

test:
	@scripts/setup.sh
	@scripts/build.sh release check fuzz aarch64 aarch64-sim camera
	@scripts/test.sh

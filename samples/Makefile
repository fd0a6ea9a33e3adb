# The sample pipeline: CSV keyframes -> animated glTF. `make demo` at the top level runs it.
# Works with -j: every output depends only on its own inputs.

QUATANIM ?= quatanim
OUT := out

.PHONY: all clean
all: $(OUT)/walk.glb $(OUT)/arm.gltf $(OUT)/spin.glb
	@echo "samples written to $(abspath $(OUT)):"
	@ls -1 $(abspath $(OUT))

$(OUT):
	mkdir -p $@

$(OUT)/walk.glb: walk.csv | $(OUT)
	$(QUATANIM) convert $< -o $@ --order zxy

$(OUT)/arm.gltf: arm.csv | $(OUT)
	$(QUATANIM) convert $< -o $@

$(OUT)/spin.glb: spin.csv | $(OUT)
	$(QUATANIM) convert $< -o $@ --fps 24

clean:
	rm -rf $(OUT)

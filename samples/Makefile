# The sample pipeline: CSV keyframes -> animated GLB -> resampled GLB -> validation report,
# plus a before/after figure. `make demo` at the top level runs it; it works with -j: every
# target depends only on its own inputs and each quatanim call is self-contained and
# deterministic (a rerun gives the same bytes, so Make's timestamps and caches behave).

QUATANIM ?= quatanim
OUT := out
NAMES := walk arm spin
TOLERANCE := 0.1

# How to read each CSV (Euler order, frame rate).
walk_OPTS := --order zxy
arm_OPTS :=
spin_OPTS := --fps 24

.PHONY: all clean
# Keep the intermediate GLBs (they are outputs too).
.SECONDARY:
all: $(NAMES:%=$(OUT)/%.small.glb) $(OUT)/arm.gltf $(OUT)/validation.json $(OUT)/walk.png
	@echo "samples written to $(abspath $(OUT)):"
	@cd $(OUT) && ls -1

$(OUT):
	mkdir -p $@

# CSV -> animated GLB (one node per target, an axis triad on each).
$(OUT)/%.glb: %.csv | $(OUT)
	$(QUATANIM) -q convert $< -o $@ $($*_OPTS)

# The same as .gltf + .bin, to show the two-file output.
$(OUT)/arm.gltf: arm.csv | $(OUT)
	$(QUATANIM) -q convert $< -o $@

# Fewest keys within the tolerance, with a per-channel report.
$(OUT)/%.small.glb: $(OUT)/%.glb
	$(QUATANIM) resample $< -o $@ --tolerance $(TOLERANCE) --report $(OUT)/$*.report.json

# Validate the resampled files (exit 1 on errors fails the build; the report is written
# whole or not at all).
$(OUT)/validation.json: $(NAMES:%=$(OUT)/%.small.glb)
	$(QUATANIM) validate $^ --format json > $@.tmp && mv $@.tmp $@

# Before/after: angular speed, key times and the error between the two.
$(OUT)/walk.png: $(OUT)/walk.glb $(OUT)/walk.small.glb
	$(QUATANIM) -q plot $< --compare $(OUT)/walk.small.glb -o $@

clean:
	rm -rf $(OUT)

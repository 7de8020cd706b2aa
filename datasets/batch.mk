# Every dataset of the manifest that has a config, through the whole pipeline:
#
#     make -j2 -f datasets/batch.mk                    # all of them, two at a time
#     make -j2 -f datasets/batch.mk NAMES="wean-hall-1 wean-hall-3"
#     make -f datasets/batch.mk DATA=../shared/datasets RUNS=/tmp/runs
#
# Each dataset NAME becomes runs/NAME/review.rrd and runs/NAME/evaluate/metrics.json; at the
# end runs/report.txt is the table of every run's metrics (`bayeslog report`). Make reruns a
# dataset only when its config (from datasets/manifest.toml) or its log changed, and
# `bayeslog run` itself then reruns only the stages that need it.
#
# DATA is the dataset cache (`bayeslog datasets fetch` fills it; default $BAYESLOG_DATA, else
# ~/.cache/bayeslog/datasets); a dataset not there yet is fetched and checked first.

BAYESLOG ?= $(if $(wildcard .venv/bin/bayeslog),.venv/bin/bayeslog,bayeslog)
DATA ?= $(or $(BAYESLOG_DATA),$(HOME)/.cache/bayeslog/datasets)
RUNS ?= runs
MANIFEST ?= $(or $(BAYESLOG_MANIFEST),$(dir $(lastword $(MAKEFILE_LIST)))manifest.toml)
export BAYESLOG_MANIFEST := $(MANIFEST)
# $(shell) does not see exported variables before make 4.4: say it.
WITH_MANIFEST := BAYESLOG_MANIFEST=$(MANIFEST) $(BAYESLOG)
NAMES ?= $(shell $(WITH_MANIFEST) datasets list --names)

METRICS := $(foreach n,$(NAMES),$(RUNS)/$(n)/evaluate/metrics.json)
# Named as targets, the configs are kept (they are what the runs were made with).
CONFIGS := $(foreach n,$(NAMES),$(RUNS)/$(n)/config.toml)

.PHONY: all
all: $(CONFIGS) $(RUNS)/report.txt

$(RUNS)/report.txt: $(METRICS)
	$(BAYESLOG) report $(addprefix $(RUNS)/,$(NAMES)) > $@.tmp && mv $@.tmp $@
	@cat $@

# The config that suits the dataset, its map path resolved in DATA.
$(RUNS)/%/config.toml: $(MANIFEST)
	$(BAYESLOG) datasets config $* --dir $(DATA) -o $@

# The log is a prerequisite once fetched (a changed log reruns the dataset); before that,
# the recipe fetches it. One recipe makes both targets (a grouped pattern rule).
.SECONDEXPANSION:
$(RUNS)/%/review.rrd $(RUNS)/%/evaluate/metrics.json: $(RUNS)/%/config.toml $$(shell $(WITH_MANIFEST) datasets path $$* --dir $(DATA) 2>/dev/null)
	$(BAYESLOG) datasets fetch $* --dir $(DATA) --quiet > /dev/null
	$(BAYESLOG) run "$$($(BAYESLOG) datasets path $* --dir $(DATA))" -o $(RUNS)/$* --config $< --quiet
	@touch $(RUNS)/$*/review.rrd $(RUNS)/$*/evaluate/metrics.json

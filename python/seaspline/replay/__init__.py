"""The causal replay of a recorded dive: settings (:mod:`.config`), the per-sample step
(:mod:`.pipeline`), the range predictors it scores (:mod:`.predictors`) and the metrics
(:mod:`.metrics`)."""

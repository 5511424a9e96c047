"""The wmr firmware's functional core: model, estimator, trackers and supervisor as pure steps."""

"""The library core: MDPs, planners, demonstrations, rewards, training, saved models, metrics, selection."""

"""The configs shipped with the package: ``neorl-torch study quickstart`` finds them by name."""

"""Command-line tools over the project's packages (calibrate, bag, topic): thin, no algorithms of their own."""

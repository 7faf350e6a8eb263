"""hipose-bop's benchmark scripts, a package so that they share helpers (``benchmarks.common``,
``benchmarks.toolkit_side_by_side``) by plain imports: run each as a module from the repository root,
``.venv/bin/python -m benchmarks.bench_render`` (benchmarks/README.md). Not part of the installed package."""

"""Missing views and MapBench's image corruptions: ``mapbench`` (the benchmark's corruptions, view masks and
their seeded draws) over ``ops`` (the image operations, each as MapBench's code computes it)."""

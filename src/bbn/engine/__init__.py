"""The engine layer: the one run loop (`runner`), the three experiments with their cache
(`experiments`) and the scaling timings (`scaling`).  Imports `bbn.world`, `bbn.agents`, `bbn.io`."""

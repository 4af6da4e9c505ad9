"""One module per source kind; see `reconbench.ingest.registry.READERS`."""

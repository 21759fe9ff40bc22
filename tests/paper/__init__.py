"""The paper's study: the benchmark worlds, the protocol, the reproduce sweep and its report."""

"""One module per lab: its procedure (design -> runs -> analysis) returning a result
that the CLI prints and stores. Each reads its sheet in ``labs/<lab>.toml``."""

"""casescan_io: the I/O module model and node (docs/io.md, docs/parameters/io_node.md)."""

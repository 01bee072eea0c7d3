"""What researchers drive simcrowd with: the command line, studies and their batches (local or
Ray), reports, the benchmark suite and the Gymnasium environments."""

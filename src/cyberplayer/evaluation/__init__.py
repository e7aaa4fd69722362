"""How a cyber player is judged: the paper's validation protocol, the equivalence
assessment over many unseen blocks, and the report and figures of both."""

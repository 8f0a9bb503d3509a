"""What the study is: its methods (one record each), the layout of a run folder, and the
one recipe that builds a run's environments and evaluates teams on them."""

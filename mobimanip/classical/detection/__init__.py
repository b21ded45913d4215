"""Object detection for the grasp stage (the paper, Sec. 3.2.1 and 4.3.2): a single-shot multibox detector in plain
PyTorch (:mod:`.boxes`, :mod:`.model`, :mod:`.loss`), its dark-light preprocessing (:mod:`.preprocess`), its run-time
wrapper and weights files (:mod:`.detector`), what every detector reports (:mod:`.output`) and the classical colour
and contour baseline (:mod:`.color`). Training, evaluation and pruning live in ``mobimanip.training.detector_*``."""

"""Training: cross-view pair batches, the training loop (``grasp-train``) and dumps for evaluation
(``grasp-predict``).  See :mod:`estimator.train.trainer`."""

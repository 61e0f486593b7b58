"""Frame-wise gesture segmentation (``surgeme segment``) and online recognition (``surgeme recognise``).

``segment`` trains a small MS-TCN per fold on per-frame features (the frozen encoder's sliding-window
embeddings, the raw kinematics, or both) and scores every frame under LOUO and LOSO with the field's
metrics; ``recognise`` plays a recording as a stream, computes flow frame by frame, and runs the encoder
and the causal MS-TCN on the windows as they complete.
"""

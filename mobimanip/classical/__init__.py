"""Classical (model-based) planning and control building blocks."""

"""The merged sequence graph: built layer by layer, merged by (memory, belief), evaluated at any theta."""

"""filtering"""

dse_add_tool(dse_view dse-view)
dse_use_view_template(dse_view)

target_sources(g3ar PRIVATE
  command_line.cc
  merge_report.cc
  pipeline.cc
  pipeline_options.cc
  workspace.cc)
